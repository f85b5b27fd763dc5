"""The shipped ONNX BlazePose against mediapipe's TFLite model run by the TFLite interpreter.

Must show: the 33 landmarks within 0.5 px on the 256×256 input and the segmentation mask (logit > 0)
with IoU ≥ 0.99, on random inputs and on the rendered photos' crops; the decoding (sigmoids, shapes)
agrees with the raw TFLite outputs."""

import numpy as np
import pytest

pytestmark = pytest.mark.oracle
pytest.importorskip("tflite_runtime")  # the TFLite interpreter: Python 3.11 tier only

from blazepose_reference import TFLiteBlazePose, reference_tflite  # noqa: E402
from character_from_photo.inference.photo import blazepose as bp  # noqa: E402
from character_from_photo.inference.photo import crops, person  # noqa: E402

from photo_fixture import rendered_photos  # noqa: F401  (session fixture: tests/fixtures/photo_fixture.py)

LANDMARK_TOL_PX = 0.5
MIN_IOU = 0.99


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    ref = TFLiteBlazePose(reference_tflite(str(tmp_path_factory.mktemp("tflite"))))
    return bp.default_model(), ref


def _compare(onnx_model, ref, crop):
    got = onnx_model.run_raw(crop)
    want = ref(crop)
    lm_got = got["Identity"].reshape(39, 5)[:33, :2]
    lm_want = want["Identity"].reshape(39, 5)[:33, :2]
    err = float(np.abs(lm_got - lm_want).max())
    m_got = got["Identity_2"].reshape(256, 256) > 0
    m_want = want["Identity_2"].reshape(256, 256) > 0
    union = (m_got | m_want).sum()
    iou = float((m_got & m_want).sum() / union) if union else 1.0
    world = float(np.abs(got["Identity_4"] - want["Identity_4"]).max())
    flag = abs(float(got["Identity_1"].ravel()[0]) - float(want["Identity_1"].ravel()[0]))
    return err, iou, int(union), world, flag


def _smooth_random(rng, n=256):
    """Random images with structure at several scales (pure noise gives an empty mask)."""
    img = np.zeros((n, n, 3), np.float32)
    for cells in (4, 16, 64):
        coarse = rng.random((cells, cells, 3)).astype(np.float32)
        img += np.kron(coarse, np.ones((n // cells, n // cells, 1), np.float32))
    return np.clip(img / 3.0 + 0.05 * rng.standard_normal((n, n, 3)).astype(np.float32), 0, 1)


def test_onnx_matches_tflite_on_random_inputs(models):
    onnx_model, ref = models
    rng = np.random.default_rng(3)
    for i in range(4):
        crop = rng.random((256, 256, 3)).astype(np.float32) if i % 2 == 0 else _smooth_random(rng)
        err, iou, union, world, flag = _compare(onnx_model, ref, crop)
        assert err <= LANDMARK_TOL_PX, f"landmarks differ by {err:.4f} px"
        if union >= 200:
            assert iou >= MIN_IOU, f"segmentation IoU {iou:.4f}"
        else:
            assert union <= 0.01 * 256 * 256
        assert world <= 1e-3 and flag <= 1e-3


def test_decoding_matches_raw_tflite(models):
    onnx_model, ref = models
    crop = _smooth_random(np.random.default_rng(5))
    out = onnx_model(crop)
    raw = ref(crop)["Identity"].reshape(39, 5)
    assert out.landmarks.shape == (33, 3) and out.world.shape == (33, 3)
    np.testing.assert_allclose(out.visibility, 1 / (1 + np.exp(-raw[:33, 3])), atol=1e-3)
    np.testing.assert_allclose(out.presence, 1 / (1 + np.exp(-raw[:33, 4])), atol=1e-3)
    assert 0.0 <= out.pose_flag <= 1.0


def test_onnx_matches_tflite_on_rendered_photos(models, rendered_photos):  # noqa: F811
    onnx_model, ref = models
    from character_from_photo.inference.photo.load import load_photo

    for item in rendered_photos:
        ph = load_photo(str(item["photo"]))
        res = person.detect_person(ph)
        crop = crops.sample_square(ph.rgb, *res.roi)
        err, iou, union, world, flag = _compare(onnx_model, ref, crop)
        assert union > 1000, "the crop should hold the person"
        assert err <= LANDMARK_TOL_PX, f"{item['photo']}: landmarks differ by {err:.4f} px"
        assert iou >= MIN_IOU, f"{item['photo']}: segmentation IoU {iou:.4f}"

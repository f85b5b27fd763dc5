"""The shipped face mesh ONNX model (assets/blazepose/face_landmark.onnx) against mediapipe's TFLite model run by
the TFLite interpreter (the corners the stage finds: test_face_mesh_corners.py).

Must show: the 468 points within 0.05 px of the TFLite interpreter's on the 192×192 input and the face flag within
1e-3, on random inputs and on the face crops of rendered photos."""

import numpy as np
import pytest

pytestmark = pytest.mark.oracle
pytest.importorskip("tflite_runtime")  # the TFLite interpreter: Python 3.11 tier only

from blazepose_reference import TFLiteBlazePose, reference_tflite  # noqa: E402
from character_from_photo.inference.photo import face_mesh as fm  # noqa: E402

POINT_TOL_PX = 0.05
FLAG_TOL = 1e-3


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    ref = TFLiteBlazePose(reference_tflite(str(tmp_path_factory.mktemp("tflite")), "face_landmark.onnx"))
    return fm.default_model(), ref


def _compare(model, ref, crop):
    got, want = model.run_raw(crop), ref(crop)
    err = float(np.abs(got["conv2d_21"].reshape(-1) - want["conv2d_21"].reshape(-1)).max())
    flag = abs(float(got["conv2d_31"].ravel()[0]) - float(want["conv2d_31"].ravel()[0]))
    return err, flag


def test_onnx_matches_tflite_on_random_inputs(models):
    model, ref = models
    rng = np.random.default_rng(5)
    for _ in range(3):
        err, flag = _compare(model, ref, rng.random((192, 192, 3)).astype(np.float32))
        assert err <= POINT_TOL_PX and flag <= FLAG_TOL, (err, flag)


@pytest.fixture(scope="module")
def texture_cases():
    from render_texture_cases import load_cases
    return load_cases()


def test_onnx_matches_tflite_on_face_crops(models, texture_cases):
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo

    model, ref = models
    for name, it in texture_cases.items():
        photo = load_photo(it["photo"])
        person = detect_person(photo)
        mesh = fm.detect_face_mesh(photo.rgb, person.landmarks2d, person.visibility)
        assert mesh is not None and mesh.presence > 0.9, f"{name}: no face found"
        M = fm._crop_frame(*fm._roi_from_mesh(mesh.points))
        err, flag = _compare(model, ref, fm.crop(photo.rgb, M))
        assert err <= POINT_TOL_PX and flag <= FLAG_TOL, f"{name}: {err} px, flag {flag}"

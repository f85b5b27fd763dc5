"""The shipped face mesh ONNX model (assets/blazepose/face_landmark.onnx) against mediapipe's TFLite model run by
the TFLite interpreter, and the face mesh stage (inference/face_mesh.py) on rendered photos with known truth.

Must show: the 468 points within 0.05 px of the TFLite interpreter's on the 192×192 input and the face flag within
1e-3, on random inputs and on a real face crop; on the rendered photos, the eye and mouth corners the stage finds in
photo pixels lie within 9 % of the face's size (outer eye corner to the other side's mouth corner, about 7 cm) of the
true corners projected by the true camera (median within 6 %), and much closer than BlazePose's own face landmarks
on a face turned 20°."""

import numpy as np
import pytest

pytest.importorskip("tflite_runtime")  # development venv only (not in the bpy-4.5 venv)

from blazepose_reference import TFLiteBlazePose, reference_tflite  # noqa: E402
from character_from_photo.inference import face_mesh as fm  # noqa: E402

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


def test_onnx_matches_tflite_on_face_crops_and_finds_the_corners(models, texture_cases):
    from builtin_eval import opencv_project
    from character_from_photo.inference.person import detect_person
    from character_from_photo.inference.photo import load_photo
    from character_from_photo.rigging.anny import load_anny
    from render_texture_cases import own_corners

    model, ref = models
    for name, it in texture_cases.items():
        photo = load_photo(it["photo"])
        person = detect_person(photo)
        mesh = fm.detect_face_mesh(photo.rgb, person.landmarks2d, person.visibility)
        assert mesh is not None and mesh.presence > 0.9, f"{name}: no face found"
        M = fm._crop_frame(*fm._roi_from_mesh(mesh.points))
        err, flag = _compare(model, ref, fm.crop(photo.rgb, M))
        assert err <= POINT_TOL_PX and flag <= FLAG_TOL, f"{name}: {err} px, flag {flag}"
        corners, _, _ = own_corners(load_anny())
        c = it["camera"]
        true_px, _ = opencv_project(c["K"], it["verts"] @ np.asarray(c["R"]).T + np.asarray(c["t"]))
        pairs = [(fm.LEFT_EYE_INNER, corners["eye.L"][0], 1), (fm.LEFT_EYE_OUTER, corners["eye.L"][1], 3),
                 (fm.RIGHT_EYE_OUTER, corners["eye.R"][0], 6), (fm.RIGHT_EYE_INNER, corners["eye.R"][1], 4),
                 (fm.MOUTH_RIGHT, corners["mouth"][0], 10), (fm.MOUTH_LEFT, corners["mouth"][1], 9)]
        size = np.linalg.norm(true_px[corners["eye.L"][1]] - true_px[corners["mouth"][0]])
        ours = np.array([np.linalg.norm(mesh.points[i, :2] - true_px[v]) for i, v, _ in pairs]) / size
        blaze = np.array([np.linalg.norm(person.landmarks2d[b] - true_px[v]) for _, v, b in pairs]) / size
        print(f"{name}: face mesh corners {np.round(100 * ours, 1)} % of the face's size off, "
              f"BlazePose's {np.round(100 * blaze, 1)} %")
        assert ours.max() <= 0.09 and np.median(ours) <= 0.06, f"{name}: corners {ours}"
        if it["meta"]["camera"]["yaw_deg"]:      # the turned face: BlazePose's face landmarks slip, the mesh's not
            assert np.mean(ours) < 0.6 * np.mean(blaze), f"{name}: the face mesh is no better than BlazePose"

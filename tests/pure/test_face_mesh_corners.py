"""The face mesh stage (inference/photo/face_mesh.py) on rendered photos with known truth (tests/fixtures/
render_texture_cases.py); its parity with mediapipe's TFLite model is test_face_mesh_parity.py (Python 3.11 tier).

Must show: the eye and mouth corners the stage finds in photo pixels lie within 9 % of the face's size (outer eye
corner to the other side's mouth corner, about 7 cm) of the true corners projected by the true camera (median within
6 %), and much closer than BlazePose's own face landmarks on a face turned 20°."""

import numpy as np
import pytest

from character_from_photo.inference.photo import face_mesh as fm

pytestmark = pytest.mark.oracle   # the true corners come from the anny package's segmentation (Python 3.11 tier)


def test_the_face_mesh_finds_the_eye_and_mouth_corners():
    from builtin_eval import opencv_project
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo
    from character_from_photo.rigging.body.anny import load_anny
    from render_texture_cases import load_cases, own_corners

    corners, _, _ = own_corners(load_anny())
    for name, it in load_cases().items():
        photo = load_photo(it["photo"])
        person = detect_person(photo)
        mesh = fm.detect_face_mesh(photo.rgb, person.landmarks2d, person.visibility)
        assert mesh is not None and mesh.presence > 0.9, f"{name}: no face found"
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

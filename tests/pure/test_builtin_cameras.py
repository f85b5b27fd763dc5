"""Built-in path under other cameras and builds than the Blender fixture's 50 mm: a phone-like 26 mm lens turned
45°, an 85 mm lens from behind, a 35 mm landscape photo. The photos are drawn here in numpy from the fixture's own
scene description (``render_people.build_case``: Anny posed and dressed, the ground-truth mesh and COCO keypoints)
with flat-shaded vertex colours; the ground-truth mask is filled triangle by triangle with skimage (independent of
the raster under test).

Targets asserted here: silhouette IoU ≥ 0.93 and mean 2D joint error ≤ 2% of height. The texture's PSNR is only
reported: resampling the photo through the estimated camera and comparing with the same photo cannot fail, so the
texture target is asserted independently in tests/pure/test_builtin_path.py (true camera, turned views). The Chamfer
distance is only reported (``-s``): the issue's 2 cm target is for the fixture's photos (tests/pure/
test_builtin_path.py); from behind and at 45° BlazePose's depth errors give 3–6 cm.
"""

import numpy as np
import pytest

import render_people as rp
from builtin_eval import aligned_chamfer, polygon_silhouette, zbuffer_raster
from character_from_photo.geometry import raster
from character_from_photo.geometry.camera import project
from character_from_photo.inference.builtin.path import reconstruct_builtin
from character_from_photo.inference.builtin.surface import vertex_normals
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import Photo
from character_from_photo.rigging.body.anny import load_anny

CASES = [
    dict(name="phone_26mm_yaw45", pose="walking", size=(768, 1024), yaw=45.0, lens=26.0, fill=0.85,
         shape=dict(gender=0.2, weight=0.7, height=0.7), shirt=(0.7, 0.6, 0.1), bottom=(0.1, 0.3, 0.2), skirt=False),
    dict(name="tele_85mm_from_behind", pose="arms_raised", size=(1024, 1024), yaw=160.0, lens=85.0, fill=0.7,
         shape=dict(gender=0.7, weight=0.2), shirt=(0.3, 0.3, 0.8), bottom=(0.3, 0.1, 0.1), skirt=False),
    dict(name="landscape_35mm", pose="a_pose", size=(640, 480), yaw=-30.0, lens=35.0, fill=0.9,
         shape=dict(gender=0.5, muscle=0.8, height=0.2), shirt=(0.9, 0.9, 0.9), bottom=(0.1, 0.1, 0.1), skirt=False),
]


def _draw(model, case):
    d = rp.build_case(model, case)
    W, H = case["size"]
    f_px = case["lens"] / 36.0 * max(W, H)
    K = np.array([[f_px, 0, W / 2.0], [0, f_px, H / 2.0], [0, 0, 1.0]])
    verts = d["verts"]
    lo, hi = verts.min(0), verts.max(0)
    R, t, _ = rp.look_at_camera((lo + hi) / 2, f_px * (hi[1] - lo[1]) / (case["fill"] * H), case["yaw"])
    p = verts @ R.T + t
    uv = p[:, :2] / p[:, 2:3] @ K[:2, :2].T + K[:2, 2]
    faces = model.faces
    fid, bary = zbuffer_raster(uv, p[:, 2], faces, H, W)      # independent of raster.rasterize
    shade = 0.55 + 0.45 * np.clip(-(vertex_normals(verts, faces) @ R.T)[:, 2], 0, 1)
    col = d["colours"] * shade[:, None]
    cov = fid >= 0
    yy = np.linspace(0, 1, H)[:, None, None]
    img = np.array([0.78, 0.82, 0.86]) * (1 - yy) + np.array([0.55, 0.55, 0.52]) * yy
    img = np.broadcast_to(img, (H, W, 3)).copy()
    img[cov] = np.einsum("nk,nkc->nc", bary[cov], col[faces[fid[cov]]])
    cam = dict(focal_px=f_px, cx=W / 2.0, cy=H / 2.0, width=W, height=H)
    ours = p * np.array([1.0, -1.0, -1.0])     # OpenCV camera axes → ours (Y up, looking down -Z)
    gt = dict(mask=polygon_silhouette(ours, faces, cam, H, W), coco17=rp.project(K, R, t, d["kp3"])[:17],
              height_px=float(np.ptp(uv[:, 1])), verts=ours, faces=faces)
    return Photo(case["name"] + ".png", img.astype(np.float32)), gt


@pytest.fixture(scope="module")
def results():
    model = load_anny()
    out = []
    for case in CASES:
        photo, gt = _draw(model, case)
        person = detect_person(photo)
        out.append((case, photo, gt, reconstruct_builtin(photo, person)))
    return out


def test_other_cameras_and_builds(results):
    for case, photo, gt, rec in results:
        H, W = gt["mask"].shape
        iou = raster.iou(polygon_silhouette(rec.verts, rec.faces, rec.camera, H, W), gt["mask"])
        kp, _ = project(rec.model.keypoints(rec.fit.verts), rec.camera)
        err = np.linalg.norm(kp - gt["coco17"], axis=1).mean() / gt["height_px"]
        uv, z = project(rec.verts, rec.camera)
        fid, bary, _ = raster.rasterize(uv, z, rec.faces, H, W)
        sel = (fid >= 0) & gt["mask"]
        N = vertex_normals(rec.verts, rec.faces)
        f, b = rec.faces[fid[sel]], bary[sel].astype(np.float64)
        pos, nrm = np.einsum("nk,nkc->nc", b, rec.verts[f]), np.einsum("nk,nkc->nc", b, N[f])
        col = rec.sampler(pos, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), None)
        psnr = 10 * np.log10(1.0 / np.mean((col - photo.rgb[sel]) ** 2))
        chamfer = aligned_chamfer(rec.verts, rec.faces, gt["verts"], gt["faces"])
        print(f"{case['name']}: IoU {iou:.3f}, 2D {100 * err:.2f}%, PSNR (same camera, reported only) "
              f"{psnr:.1f} dB, Chamfer {100 * chamfer:.2f} cm")
        assert iou >= 0.93, f"{case['name']}: IoU {iou:.3f}"
        assert err <= 0.02, f"{case['name']}: 2D error {100 * err:.2f}%"

"""The rendered-photo fixture's ground truth is self-consistent (checked against independent computations)."""

import numpy as np
from PIL import Image

from character_from_photo.rigging.body.anny import load_anny


def _project(cam, X):
    p = X @ cam["R"].T + cam["t"]
    return (p[:, :2] / p[:, 2:3]) @ cam["K"][:2, :2].T + cam["K"][:2, 2], p[:, 2]


def _dilate(mask, r):
    out = np.zeros_like(mask)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


def test_fixture_ground_truth(rendered_photos):
    assert len(rendered_photos) >= 3
    sizes = set()
    for item in rendered_photos:
        rgb = np.asarray(Image.open(item["photo"]))
        H, W = item["mask"].shape
        sizes.add((W, H))
        assert rgb.shape == (H, W, 3)
        mask = item["mask"]
        rows = np.nonzero(mask.any(1))[0]
        cols = np.nonzero(mask.any(0))[0]
        # the mask's bbox matches the projected mesh (independent: Blender's rasteriser vs our projection)
        uv, depth = _project(item["camera"], item["verts"])
        assert (depth > 0).all()
        assert abs((rows[-1] + 1 - rows[0]) - (uv[:, 1].max() - uv[:, 1].min())) < 3.0
        assert abs((cols[-1] + 1 - cols[0]) - (uv[:, 0].max() - uv[:, 0].min())) < 3.0
        assert abs(rows[0] - uv[:, 1].min()) < 2.0 and abs(cols[0] - uv[:, 0].min()) < 2.0
        assert 0.70 * H <= item["height_px"] <= 0.86 * H
        # every projected vertex falls in the mask, up to the silhouette's anti-aliased pixel
        px = np.clip(np.floor(uv).astype(int), 0, [W - 1, H - 1])
        assert _dilate(mask, 1)[px[:, 1], px[:, 0]].all(), item["name"]
        assert mask[px[:, 1], px[:, 0]].mean() > 0.9
        # keypoints: inside the (slightly dilated) mask, and re-derived from the mesh by the regressor
        kp = item["coco17"]
        assert kp.shape == (17, 2)
        ki = np.clip(np.floor(kp).astype(int), 0, [W - 1, H - 1])
        assert _dilate(mask, 3)[ki[:, 1], ki[:, 0]].all(), item["name"]
        model = load_anny()
        posed = model.forward(item["shape"], item["pose"], item["translation"])
        nb = item["body_vertex_count"]
        assert np.abs(posed.verts - item["verts"][:nb]).max() < 1e-9
        kp_again, _ = _project(item["camera"], model.keypoints(posed.verts))
        assert np.abs(kp_again - kp).max() < 1e-6
        # the person's left side is on the image's right in a frontal view
        if abs(item["camera"]["yaw_deg"]) < 30:
            assert kp[5, 0] > kp[6, 0] and kp[11, 0] > kp[12, 0]
        # skin vs clothing contrast: the photo inside the mask is not one flat colour
        inside = rgb[mask].astype(float)
        assert inside.std(0).mean() > 15
    assert any(w != h for w, h in sizes)

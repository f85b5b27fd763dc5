"""Loose garments as one surface (inference/builtin/garment.py), on the fixture renders that wear real cloth meshes: a skirt
while walking, a long dress standing, a long coat with the arms crossed (tests/fixtures/render_people.py).

The truth is the render's own meshes (body and cloth, in the true camera); the silhouette is scan-converted by
skimage (builtin_eval.polygon_silhouette), the Chamfer distance measured after a similarity ICP (builtin_eval), and
the walking clip is plain linear blend skinning of the finished character with a gait written here.
"""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from builtin_eval import aligned_chamfer, gt_in_camera_frame, polygon_silhouette
from character_from_photo.inference.builtin import garment
from character_from_photo.geometry import raster
from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import load_photo
from character_from_photo.geometry.rotations import rodrigues
from character_from_photo.rigging.unpose import repose

LOOSE = ("walking_slim_skirt", "standing_long_dress", "arms_crossed_coat")


@pytest.fixture(scope="module")
def recs(rendered_photos):
    out = {}
    for item in rendered_photos:
        photo = load_photo(item["photo"])
        rec = reconstruct_builtin(photo, detect_person(photo), {"texture": False})
        out[item["name"]] = (item, rec)
    return out


def test_a_garment_is_found_on_loose_outfits_only(recs):
    for name, (item, rec) in recs.items():
        assert (rec.garment is not None) == (name in LOOSE), f"{name}: garment {rec.garment is not None}"


def test_loose_outfits_match_the_outline_and_the_true_surface(recs):
    for name in LOOSE:
        item, rec = recs[name]
        H, W = item["mask"].shape
        iou = raster.iou(polygon_silhouette(rec.verts, rec.faces, rec.camera, H, W), item["mask"])
        assert iou >= 0.93, f"{name}: silhouette IoU {iou:.3f}"
        # the whole clothed truth: the body and its cloth sheets
        d = aligned_chamfer(rec.verts, rec.faces, gt_in_camera_frame(item), item["faces"])
        assert d <= 0.03, f"{name}: Chamfer {100 * d:.2f} cm"


def _edges(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, c = np.unique(e, axis=0, return_counts=True)
    return u, c


def test_the_garment_is_one_piece_between_the_legs_open_at_the_hem(recs):
    for name in LOOSE:
        item, rec = recs[name]
        g = rec.garment
        edges, count = _edges(g.faces)
        n = len(g.verts)
        A = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
        assert connected_components(A, directed=False)[0] == 1, f"{name}: the garment is in pieces"
        # open at the waist and the hem: the boundary edges are exactly the top and bottom rings
        boundary = np.unique(edges[count == 1])
        assert set(np.round(g.t[boundary], 6)) == {0.0, 1.0}, f"{name}: boundary not only at waist and hem"
        assert np.all(count <= 2)
        # it passes in front of and behind the gap between the legs, below the crotch
        names = list(rec.model.joint_names)
        hl, hr = rec.fit.joints[names.index("upperleg01.L")], rec.fit.joints[names.index("upperleg01.R")]
        left, up, fwd = rec.fit.rotmats[0].T       # the body's axes in the camera frame (root rotation's columns)
        p = g.verts - 0.5 * (hl + hr)
        s = p @ left / (0.5 * np.linalg.norm(hl - hr))
        middle = ((p @ up) < -0.08) & (np.abs(s) < 0.3)
        depth = p @ fwd
        assert (middle & (depth > 0.05)).any() and (middle & (depth < -0.05)).any(), f"{name}: no bridge"


def _gait(character, frames=24, thigh_deg=35.0, knee_deg=55.0):
    """Local rotations (frames × J × 3×3, relative to the rest pose) of a walking cycle: thighs swinging about the
    body's left-right axis in opposition, knees bending on the back swing."""
    names = list(character.joint_names)
    J = len(names)
    out = np.tile(np.eye(3), (frames, J, 1, 1))
    phase = np.linspace(0.0, 2 * np.pi, frames, endpoint=False)
    for side, sign in (("L", 1.0), ("R", -1.0)):
        swing = sign * np.radians(thigh_deg) * np.sin(phase)
        knee = np.radians(knee_deg) * np.clip(-np.sin(phase * sign), 0, None)
        out[:, names.index(f"upperleg01.{side}")] = rodrigues(np.outer(-swing, [1.0, 0, 0]))
        out[:, names.index(f"lowerleg01.{side}")] = rodrigues(np.outer(knee, [1.0, 0, 0]))
    return out


def test_walking_stretches_no_garment_edge_more_than_three_times(recs):
    for name in LOOSE:
        item, rec = recs[name]
        ch = character_from_builtin(rec)
        nb = rec.n_body
        edges, _ = _edges(rec.garment.faces + nb)
        rest_len = np.linalg.norm(ch.rest_verts[edges[:, 0]] - ch.rest_verts[edges[:, 1]], axis=1)
        worst = 0.0
        for R in _gait(ch):
            posed = repose(ch.rest_verts, ch.skin_indices, ch.skin_weights.astype(np.float64), ch.rest_joints,
                           ch.parents, R)
            length = np.linalg.norm(posed[edges[:, 0]] - posed[edges[:, 1]], axis=1)
            worst = max(worst, float((length / rest_len).max()))
        assert worst <= 3.0, f"{name}: a garment edge stretches {worst:.2f}× while walking"


def test_the_garment_hangs_smoothly_without_ring_ripples(recs):
    """The rings' depth changes smoothly from ring to ring between a tenth of the way down (below the waist, which is
    tucked in on purpose) and four fifths (above the hem): the true cloth is a smooth flare, and a ripple at the
    rings' spacing (the legs' per-row depth read from whichever vertices fall in each photo row) shades as horizontal
    ridges in Blender."""
    for name in LOOSE:
        _, rec = recs[name]
        rings = rec.garment.verts.reshape(-1, garment.SEGMENTS, 3)
        t = rec.garment.t.reshape(-1, garment.SEGMENTS)[:, 0]   # 0 at the waist, 1 at the hem
        depth = np.ptp(rings[..., 2], axis=1) / 2
        second = np.abs(depth[:-2] - 2 * depth[1:-1] + depth[2:])   # centred on rings 1 … n-2
        inside = (t[:-2] >= 0.1) & (t[2:] <= 0.8)
        assert inside.sum() >= 5, f"{name}: only {inside.sum()} rings between the waist and the hem"
        ripple = second[inside].max()
        assert ripple <= 0.015, f"{name}: the garment's depth ripples by {100 * ripple:.2f} cm from ring to ring"

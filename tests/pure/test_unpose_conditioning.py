"""Un-posing stays bounded at sharply bent joints (rigging/unpose.conditioned_inverse).

A clothed surface is the posed Anny body pushed out along its normals; elbows and knees bent to 150°, 170° and
180°. With the skin weights held fixed, un-posing is affine in the clothed positions, so un-posing the surface at
offset d and at offset 2d differ by exactly what un-posing does to an offset of d: its length must stay within 1.5×
|d| everywhere (the exact inverse magnifies it 2.8× at 137° and cannot invert a 180° joint at all).
"""

import numpy as np
import pytest

from character_from_photo.rigging import unpose
from character_from_photo.rigging.body.anny import load_anny
from character_from_photo.geometry.mesh import vertex_normals
from character_from_photo.geometry.rotations import rodrigues
from character_from_photo.rigging.weights import transfer_weights


def _bent(model, deg):
    shape = model.zero_shape()
    R = np.tile(np.eye(3), (model.n_joints, 1, 1))
    _, joints = model.shaped(shape)
    names = list(model.joint_names)
    for side in ("L", "R"):
        upper = joints[names.index(f"lowerarm01.{side}")] - joints[names.index(f"upperarm01.{side}")]
        axis = np.cross(upper, [0.0, 0.0, 1.0])
        axis /= np.linalg.norm(axis)
        R[names.index(f"lowerarm01.{side}")] = rodrigues(axis * np.radians(deg))
        R[names.index(f"lowerleg01.{side}")] = rodrigues(np.array([1.0, 0, 0]) * np.radians(deg))
    return shape, R


@pytest.mark.parametrize("deg", [150.0, 170.0, 180.0])
def test_offsets_grow_at_most_one_and_a_half_times(deg):
    model = load_anny()
    shape, R = _bent(model, deg)
    posed = model.forward(shape, R)
    n = vertex_normals(posed.verts, model.faces)
    d = 0.02 * n
    skin = transfer_weights(posed.verts, model.faces, model.weights, model.parents, posed.verts, model.faces)
    r1 = unpose.unpose(model, shape, R, None, posed.verts + d, model.faces, skin=skin)
    r2 = unpose.unpose(model, shape, R, None, posed.verts + 2 * d, model.faces, skin=skin)
    assert np.all(np.isfinite(r1.rest_verts)) and np.all(np.isfinite(r2.rest_verts))
    gain = np.linalg.norm(r2.rest_verts - r1.rest_verts, axis=1) / np.linalg.norm(d, axis=1)
    assert gain.max() <= 1.5 + 1e-6, f"an offset grew {gain.max():.2f}× at {deg}°"
    # the bend really is ill-conditioned there (so the bound is not met by accident)
    assert r1.ill_conditioned > 50


def test_well_conditioned_vertices_keep_the_exact_inverse():
    """Away from sharp bends nothing changes: a mild pose round-trips through repose exactly."""
    model = load_anny()
    rng = np.random.default_rng(4)
    R = rodrigues(rng.normal(0, 0.15, (model.n_joints, 3)))
    shape = model.zero_shape()
    posed = model.forward(shape, R)
    x = posed.verts + 0.01 * vertex_normals(posed.verts, model.faces)
    rig = unpose.unpose(model, shape, R, None, x, model.faces)
    assert rig.ill_conditioned == 0
    back = unpose.repose(rig.rest_verts, rig.skin.indices, rig.skin.weights.astype(np.float64), rig.rest_joints,
                         model.parents, rig.photo_pose, rig.photo_translation)
    assert np.abs(back - x).max() < 1e-9

"""Un-posing: exact against the body model's own template, clothing of known height kept on the rest body
(with a random-weights control), rest poses, pose offsets."""

import copy
import dataclasses

import numpy as np
import pytest
import trimesh

from character_from_photo.rigging.body import skinning, smpl
from character_from_photo.rigging import unpose, weights
from character_from_photo.geometry.rotations import rodrigues

import synthetic_smpl
from surface_distance import clothing_kept, distance_to_surface, quantiles_mm


@pytest.fixture(scope="module")
def model(repo_root):
    return smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])


@pytest.fixture(scope="module")
def pose():
    rng = np.random.default_rng(11)
    return rng.normal(0, 1, 10), rodrigues(rng.normal(0, 0.35, (24, 3))), np.array([0.2, -0.1, 1.5])


def test_unposing_the_body_itself_recovers_its_template(model, pose):
    """Oracle: the model's own shaped template. A body with ≤ 4 influences per vertex, posed by the model
    (pose blend shapes included), un-posed to the zero pose with its own weights, is the template again."""
    beta, R, t = pose
    m4 = copy.copy(model)
    m4.weights = weights.to_dense(*weights.prune(model.weights, 4), 24)
    posed = m4.forward(beta, R, t)
    rig = unpose.unpose(m4, beta, R, t, posed.verts, m4.faces, rest_pose="zero",
                        weight_options=dict(iterations=0, near=10, far=11))
    template, joints = m4.shaped(beta)
    assert np.abs(rig.rest_verts - template).max() < 1e-5
    np.testing.assert_allclose(rig.rest_joints, joints, atol=1e-12)
    np.testing.assert_allclose(rig.photo_pose, R, atol=1e-12)  # relative to the zero pose: the pose itself
    # without removing the pose blend shapes the result is off by them
    kept = unpose.unpose(m4, beta, R, t, posed.verts, m4.faces, rest_pose="zero", remove_pose_offsets=False,
                         skin=rig.skin)
    assert np.abs(kept.rest_verts - template).max() > 1e-3


def _clothed(model, beta, R, t, thickness=0.015):
    """The posed body, subdivided, every vertex pushed ``thickness`` out along its normal: clothing whose
    height above the body is known."""
    posed = model.forward(beta, R, t)
    mesh = trimesh.Trimesh(posed.verts, model.faces, process=False).subdivide()
    return posed, mesh.vertices + thickness * mesh.vertex_normals, mesh.faces


def test_unposed_clothing_keeps_its_height_on_the_rest_body(model, pose):
    """Oracle: the body model's own rest-pose body (SMPL's forward with the rest rotations, checked against smplx)
    and the clothing's known 15 mm height above it. A round trip repose(unpose(x)) = x would hold for any weights;
    this does not (control below)."""
    beta, R, t = pose
    posed, clothed, faces = _clothed(model, beta, R, t)
    for rest_pose in ("A", "T"):
        rig = unpose.unpose(model, beta, R, t, clothed, faces, rest_pose=rest_pose)
        rest_body = model.forward(beta, rig.rest_rotmats).verts
        height = distance_to_surface(rig.rest_verts, rest_body, model.faces, signed=True)
        change = np.abs(height - 0.015)
        print(f"{rest_pose}-pose: |height − 15 mm| quantiles 50/80/90/95/99 (mm): {quantiles_mm(change)}")
        assert clothing_kept(change)
        assert np.abs(rig.pose_offsets).max() > 1e-3  # offsets were really removed
        np.testing.assert_allclose(rig.skin.weights.sum(axis=1), 1, atol=1e-6)
        assert rig.skin.indices.shape[1] == 4


def test_unposing_with_random_weights_is_caught(model, pose):
    """The broken variant: the same un-posing with each vertex's bones replaced by random ones."""
    beta, R, t = pose
    posed, clothed, faces = _clothed(model, beta, R, t)
    good = unpose.unpose(model, beta, R, t, clothed, faces)
    rng = np.random.default_rng(1)
    wrong = dataclasses.replace(good.skin, indices=rng.integers(0, 24, good.skin.indices.shape).astype(good.skin.indices.dtype))
    rig = unpose.unpose(model, beta, R, t, clothed, faces, skin=wrong)
    height = distance_to_surface(rig.rest_verts, model.forward(beta, rig.rest_rotmats).verts, model.faces, signed=True)
    change = np.abs(height - 0.015)
    print(f"random weights: |height − 15 mm| quantiles (mm): {quantiles_mm(change)}")
    assert not clothing_kept(change)


def test_rest_poses(model):
    beta = np.zeros(10)
    for kind, drop in (("A", 45.0), ("T", 0.0)):
        R = unpose.rest_pose_rotations(model, beta, kind)
        joints = model.forward(beta, R).joints
        for shoulder, elbow, wrist in ((16, 18, 20), (17, 19, 21)):
            d = joints[elbow] - joints[shoulder]
            assert abs(d[2]) < 1e-9  # in the frontal plane
            assert np.degrees(np.arctan2(-d[1], abs(d[0]))) == pytest.approx(drop, abs=1e-6)
            # the forearm follows the upper arm (the zero pose's arm stays straight-ish relative to it)
            assert np.linalg.norm(joints[wrist] - joints[elbow]) == pytest.approx(
                np.linalg.norm(model.shaped(beta)[1][wrist] - model.shaped(beta)[1][elbow]), abs=1e-9)
        untouched = [j for j in range(24) if j not in (16, 17)]
        np.testing.assert_allclose(R[untouched], np.eye(3)[None].repeat(22, 0))


def test_relative_rotations_compose(model):
    rng = np.random.default_rng(5)
    R = rodrigues(rng.normal(0, 0.5, (24, 3)))
    rest = unpose.rest_pose_rotations(model, None, "A")
    Q = unpose.relative_rotations(R, rest, model.parents)
    W = unpose.world_rotations
    np.testing.assert_allclose(W(Q, model.parents) @ W(rest, model.parents), W(R, model.parents), atol=1e-12)
    # and the character's skeleton lands on the body's posed joints
    joints_rest = model.forward(None, rest).joints
    G, posed_joints = skinning.forward_kinematics(Q, joints_rest, model.parents, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(posed_joints, model.forward(None, R, [0.1, 0.2, 0.3]).joints, atol=1e-12)


def test_anny_rest_poses_and_unposing(repo_root):
    from character_from_photo.rigging.body import anny

    model = anny.load_anny()
    shape = model.zero_shape()
    arms = unpose.arm_joints(model)
    for kind, drop in (("A", 45.0), ("T", 0.0)):
        joints = model.forward(shape, unpose.rest_pose_rotations(model, shape, kind)).joints
        for shoulder, elbow in arms.values():
            d = joints[elbow] - joints[shoulder]
            assert np.degrees(np.arctan2(-d[1], abs(d[0]))) == pytest.approx(drop, abs=1e-6)
    # un-posing a clothed Anny (1 cm out along the normals) keeps the clothing on Anny's own rest body
    rng = np.random.default_rng(2)
    R = rodrigues(rng.normal(0, 0.2, (model.n_joints, 3)))
    posed = model.forward(shape, R, [0, 0.1, 0])
    mesh = trimesh.Trimesh(posed.verts, model.faces, process=False)
    clothed = mesh.vertices + 0.01 * mesh.vertex_normals
    rig = unpose.unpose(model, shape, R, [0, 0.1, 0], clothed, model.faces)
    height = distance_to_surface(rig.rest_verts, model.forward(shape, rig.rest_rotmats).verts, model.faces, signed=True)
    change = np.abs(height - 0.01)
    print(f"Anny: |height − 10 mm| quantiles (mm): {quantiles_mm(change)}")
    assert clothing_kept(change)

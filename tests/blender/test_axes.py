"""scene/axes.py: the one body-to-Blender conversion against Blender's own axis_conversion, and bone names that
need escaping in RNA paths (a quote, a backslash) still drive the photo pose built by scene/build.py."""

import dataclasses
import importlib

import bpy
import numpy as np
import pytest
from bpy_extras.io_utils import axis_conversion

import synthetic_smpl


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def test_conversion_is_blenders_own_axis_conversion(addon):
    axes = _mod(addon, "scene.axes")
    # body frame: facing +Z, Y up; Blender: facing -Y, Z up (the convention Blender's importers use)
    oracle = np.array(axis_conversion(from_forward="Z", from_up="Y", to_forward="-Y", to_up="Z"))
    np.testing.assert_array_equal(axes.BLENDER_FROM_BODY, oracle)
    p = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(axes.to_blender(p), p @ oracle.T)
    np.testing.assert_allclose(axes.from_blender(axes.to_blender(p)), p)
    R = _mod(addon, "geometry.rotations").rodrigues(np.random.default_rng(1).normal(size=(4, 3)))
    # a rotation converted to Blender's axes rotates converted points the same way
    np.testing.assert_allclose(np.einsum("nij,nj->ni", axes.rotations_to_blender(R), axes.to_blender(p[:4])),
                               axes.to_blender(np.einsum("nij,nj->ni", R, p[:4])), atol=1e-12)
    np.testing.assert_allclose(axes.rotations_from_blender(axes.rotations_to_blender(R)), R, atol=1e-12)


def test_pose_bone_path_resolves_for_awkward_names(addon, clean_scene):
    axes = _mod(addon, "scene.axes")
    arm = bpy.data.objects.new("A", bpy.data.armatures.new("A"))
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    names = ['plain', 'say "hi"', 'back\\slash', "it's"]
    bpy.ops.object.mode_set(mode="EDIT")
    for i, n in enumerate(names):
        eb = arm.data.edit_bones.new(n)
        eb.head, eb.tail = (i, 0, 0), (i, 0, 1)
    bpy.ops.object.mode_set(mode="OBJECT")
    for n in names:
        assert arm.path_resolve(axes.pose_bone_path(n)) == arm.pose.bones[n]
    R = axes.rest_orientations(arm, names)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(R, [np.array(arm.data.bones[n].matrix_local)[:3, :3] for n in names], atol=1e-6)


@pytest.fixture(scope="module")
def quoted_character(addon, repo_root):
    """A synthetic SMPL character whose bone names hold a quote and a backslash."""
    smpl = _mod(addon, "rigging.body.smpl")
    unpose = _mod(addon, "rigging.unpose")
    Character = _mod(addon, "rigging.character").Character
    model = smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])
    rng = np.random.default_rng(5)
    beta = rng.normal(0, 1, 10)
    R = _mod(addon, "geometry.rotations").rodrigues(rng.normal(0, 0.3, (model.n_joints, 3)))
    t = np.array([0.1, 0.0, 0.5])
    posed = model.forward(beta, R, t)
    rig = unpose.unpose(model, beta, R, t, posed.verts, model.faces, rest_pose="A")
    names = [f'{n} "{i}"' if i % 2 else f"{n}\\{i}" for i, n in enumerate(model.joint_names)]
    ch = Character(name="Quoted", rest_verts=rig.rest_verts, faces=np.asarray(model.faces, dtype=np.int32),
                   joint_names=names, parents=np.asarray(model.parents), rest_joints=rig.rest_joints,
                   skin_indices=rig.skin.indices, skin_weights=rig.skin.weights,
                   photo_pose=rig.photo_pose, photo_translation=rig.photo_translation, metadata={})
    return dataclasses.replace(ch).validate()


def test_quoted_bone_names_drive_the_photo_pose(addon, clean_scene, quoted_character):
    """Fails with unescaped paths: ``pose.bones["x "1""]`` resolves to nothing and the bones never move."""
    build = _mod(addon, "scene.build")
    unpose = _mod(addon, "rigging.unpose")
    ch = quoted_character
    arm, mesh = build.build_character(ch, bpy.context)
    bag = arm.animation_data.nla_tracks[build.PHOTO_POSE].strips[0].action.layers[0].strips[0].channelbag(
        arm.animation_data.nla_tracks[build.PHOTO_POSE].strips[0].action.slots[0])
    for fc in bag.fcurves:
        arm.path_resolve(fc.data_path)  # raises ValueError for a path that names no bone
    assert build.show_photo_pose(arm, True)
    bpy.context.scene.frame_set(1)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    ref = build.to_blender(unpose.repose(ch.rest_verts, ch.skin_indices, ch.skin_weights.astype(np.float64),
                                         ch.rest_joints, ch.parents, ch.photo_pose, ch.photo_translation))
    assert np.abs(got - build.to_blender(ch.rest_verts)).max() > 0.05  # the photo pose is not the rest pose
    assert np.abs(got - ref).max() < 1e-4

"""The learned path end to end with stand-in models, built in Blender: Blender's Armature modifier deforms the
character exactly as our skinning says (Blender is the oracle for the skinning and for how the photo pose lands
on the bones). That the rest mesh itself is right is test_learned_path's (pure tier) clothing-height check."""

import importlib

import bpy
import numpy as np
import pytest

import onnx  # noqa: E402,F401  the stand-in models are written with onnx (both dev venvs have it)
import learned_standins as S  # noqa: E402
import synthetic_smpl  # noqa: E402


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


@pytest.fixture(scope="module")
def learned(addon, repo_root, tmp_path_factory):
    smpl = _mod(addon, "rigging.body.smpl")
    model = smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])
    hmr, pifu = _mod(addon, "inference.learned.hmr"), _mod(addon, "inference.learned.pifu")
    scene = S.learned_scene(model, _mod(addon, "geometry.rotations").rodrigues,
                            str(tmp_path_factory.mktemp("standins")), _mod(addon, "inference.photo.load").Photo,
                            lambda m: hmr.crop_to_crop(hmr.spin_box(m), pifu.person_box(m)))
    return _mod(addon, "inference.learned.path").reconstruct(scene.photo, scene.folder, model, resolution=64,
                                                             name="Learned")


def test_learned_character_deforms_in_blender_as_in_numpy(addon, clean_scene, learned):
    build = _mod(addon, "scene.build")
    unpose = _mod(addon, "rigging.unpose")
    ch = learned.character
    arm, mesh = build.build_character(ch, bpy.context)
    build.pose_armature(arm, ch.joint_names, ch.photo_pose, ch.photo_translation)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    ref = unpose.repose(ch.rest_verts, ch.skin_indices, ch.skin_weights.astype(np.float64), ch.rest_joints,
                        ch.parents, ch.photo_pose, ch.photo_translation)
    assert np.abs(got - build.to_blender(ref)).max() < 1e-4
    # the photo pose brings back the aligned PIFu mesh, up to the SMPL pose offsets un-posing removed
    off = np.abs(learned.rig.pose_offsets).max()
    assert np.abs(got - build.to_blender(learned.world_verts)).max() < 3 * off + 1e-4
    assert np.abs(got - build.to_blender(ch.rest_verts)).max() > 0.05  # the photo pose really moved it

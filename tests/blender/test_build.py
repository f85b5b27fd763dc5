"""Blender is the oracle: the built character deforms in Blender exactly as our numpy skinning says."""

import importlib
import json

import bpy
import numpy as np
import pytest

import synthetic_smpl


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _character_from(addon, model, beta, name, body_model):
    """The body itself as the 'clothed' mesh: posed, rigged and un-posed to an A-pose by the core."""
    skinning = _mod(addon, "rigging.body.skinning")
    unpose = _mod(addon, "rigging.unpose")
    Character = _mod(addon, "rigging.character").Character
    rng = np.random.default_rng(21)
    J = model.n_joints
    R, t = _mod(addon, "geometry.rotations").rodrigues(rng.normal(0, 0.3, (J, 3))), np.array([0.1, 0.0, 0.5])
    posed = model.forward(beta, R, t)
    rig = unpose.unpose(model, beta, R, t, posed.verts, model.faces, rest_pose="A")
    F, V = len(model.faces), len(posed.verts)
    ch = Character(
        name=name, rest_verts=rig.rest_verts, faces=np.asarray(model.faces, dtype=np.int32),
        joint_names=list(model.joint_names), parents=np.asarray(model.parents), rest_joints=rig.rest_joints,
        skin_indices=rig.skin.indices, skin_weights=rig.skin.weights,
        loop_uvs=rng.random((F, 3, 2)).astype(np.float32), vertex_colors=rng.random((V, 3)).astype(np.float32),
        photo_pose=rig.photo_pose, photo_translation=rig.photo_translation,
        metadata={"body_model": body_model, "source": "synthetic", "version": 1})
    return ch.validate()


@pytest.fixture(scope="module")
def character(addon, repo_root):
    smpl = _mod(addon, "rigging.body.smpl")
    model = smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])
    return _character_from(addon, model, np.random.default_rng(2).normal(0, 1, 10), "Synth", "smpl")


@pytest.fixture(scope="module")
def anny_character(addon, repo_root):
    anny = _mod(addon, "rigging.body.anny")
    model = anny.load_anny()
    return _character_from(addon, model, model.zero_shape(), "Anny", "anny")


def test_anny_character_deforms_like_numpy(addon, clean_scene, anny_character):
    build = _mod(addon, "scene.build")
    ch = anny_character
    arm, mesh = build.build_character(ch, bpy.context)
    assert len(arm.data.bones) == len(ch.joint_names) and len(mesh.vertex_groups) == len(ch.joint_names)
    rng = np.random.default_rng(8)
    for pb, q in zip((arm.pose.bones[n] for n in ch.joint_names), _random_quat(rng, len(ch.joint_names))):
        pb.rotation_quaternion = q.tolist()
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    Q, t = build.scene_pose_to_numpy(arm, ch.joint_names)
    assert np.abs(got - _numpy_pose(addon, ch, Q, t)).max() < 1e-4
    assert build.show_photo_pose(arm, True)
    bpy.context.scene.frame_set(1)
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    assert np.abs(got - _numpy_pose(addon, ch, ch.photo_pose, ch.photo_translation)).max() < 1e-4


def _numpy_pose(addon, ch, Q, t):
    unpose = _mod(addon, "rigging.unpose")
    build = _mod(addon, "scene.build")
    return build.to_blender(unpose.repose(ch.rest_verts, ch.skin_indices, ch.skin_weights.astype(np.float64),
                                          ch.rest_joints, ch.parents, Q, t))


def _random_quat(rng, n):
    q = rng.normal(size=(n, 4))
    q[:, 0] += 2.0  # rotations of up to ~100°, not wild flips
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_random_pose_matches_numpy_skinning(addon, clean_scene, character):
    build = _mod(addon, "scene.build")
    arm, mesh = build.build_character(character, bpy.context)
    rng = np.random.default_rng(4)
    quats = _random_quat(rng, len(character.joint_names))
    for pb, q in zip((arm.pose.bones[n] for n in character.joint_names), quats):
        pb.rotation_quaternion = q.tolist()
    arm.pose.bones[character.joint_names[0]].location = (0.1, -0.2, 0.3)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    Q, t = build.scene_pose_to_numpy(arm, character.joint_names)
    ref = _numpy_pose(addon, character, Q, t)
    assert np.abs(got - ref).max() < 1e-4
    assert np.abs(got - build.to_blender(character.rest_verts)).max() > 0.05  # it really moved

    # the other direction: our rotations → Blender pose → same deformation
    Q2 = _mod(addon, "geometry.rotations").rodrigues(rng.normal(0, 0.5, (24, 3)))
    t2 = np.array([0.3, -0.1, 0.2])
    build.pose_armature(arm, character.joint_names, Q2, t2)
    dg.update()
    got2 = build.evaluated_vertices(mesh, dg)
    assert np.abs(got2 - _numpy_pose(addon, character, Q2, t2)).max() < 1e-4
    Q3, t3 = build.scene_pose_to_numpy(arm, character.joint_names)
    np.testing.assert_allclose(Q3, Q2, atol=1e-5)
    np.testing.assert_allclose(t3, t2, atol=1e-6)


def test_structure(addon, clean_scene, character):
    import dataclasses

    build = _mod(addon, "scene.build")
    texture = np.zeros((4, 8, 4), np.uint8)
    texture[0, 0] = [255, 0, 0, 255]  # top-left texel of the image
    arm, mesh = build.build_character(dataclasses.replace(character, texture=texture), bpy.context,
                                      collection_name="My Character")
    coll = bpy.data.collections["My Character"]
    assert set(coll.objects) == {arm, mesh} and coll.name in bpy.context.scene.collection.children
    assert mesh.parent is arm and arm.type == "ARMATURE"
    mods = [m for m in mesh.modifiers if m.type == "ARMATURE"]
    assert len(mods) == 1 and mods[0].object is arm and mods[0].use_vertex_groups
    # bones: names, heads at the joints (after the axis conversion), parents
    assert sorted(b.name for b in arm.data.bones) == sorted(character.joint_names)
    bones = [arm.data.bones[n] for n in character.joint_names]
    heads = np.array([b.head_local for b in bones])
    np.testing.assert_allclose(heads, build.to_blender(character.rest_joints), atol=1e-6)
    for j, b in enumerate(bones):
        p = character.parents[j]
        assert (b.parent.name if b.parent else None) == (character.joint_names[p] if p >= 0 else None)
        assert b.length > 1e-3 and b.use_deform
    for name in ("pelvis", "spine1", "spine3", "neck"):  # the spine runs up (Z up), not into a hip or collar
        b = arm.data.bones[name]
        assert b.tail_local.z - b.head_local.z > 0.5 * b.length
    # consistent rolls: every bone's local Z axis points forward (−Y) or, for bones along ±Y, up
    for b in bones:
        z = np.array(b.matrix_local)[:3, 2]
        y = np.array(b.matrix_local)[:3, 1]
        assert (z[1] < -0.3) if abs(y[1]) < 0.9 else (z[2] > 0.3)
    # vertex groups hold exactly our weights
    names = [g.name for g in mesh.vertex_groups]
    assert names == character.joint_names
    dense = np.zeros((6890, 24))
    for v in mesh.data.vertices:  # test-side read-back only
        for g in v.groups:
            dense[v.index, g.group] = g.weight
    ref = np.zeros((6890, 24))
    np.add.at(ref, (np.arange(6890)[:, None], character.skin_indices), character.skin_weights)
    assert np.abs(dense - ref).max() < 1e-6
    # mesh data
    assert len(mesh.data.vertices) == 6890 and len(mesh.data.polygons) == len(character.faces)
    loops = np.empty(len(mesh.data.loops), dtype=np.int32)
    mesh.data.loops.foreach_get("vertex_index", loops)
    np.testing.assert_array_equal(loops.reshape(-1, 3), character.faces)
    uv = np.empty(len(mesh.data.loops) * 2, dtype=np.float32)
    mesh.data.uv_layers["UVMap"].data.foreach_get("uv", uv)
    np.testing.assert_allclose(uv.reshape(-1, 3, 2), character.loop_uvs, atol=1e-7)
    assert len(mesh.data.materials) == 1 and mesh.data.materials[0] is not None
    col = np.empty(6890 * 4, dtype=np.float32)
    mesh.data.color_attributes["Col"].data.foreach_get("color_srgb", col)
    np.testing.assert_allclose(col.reshape(-1, 4)[:, :3], character.vertex_colors, atol=1e-3)  # stored linear
    nodes = mesh.data.materials[0].node_tree.nodes
    img = next(n.image for n in nodes if n.type == "TEX_IMAGE")
    assert img.packed_file is not None and tuple(img.size) == (8, 4)
    px = np.empty(8 * 4 * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    np.testing.assert_allclose(px.reshape(4, 8, 4)[3, 0], [1, 0, 0, 1])  # Blender rows run bottom-up
    # provenance
    assert json.loads(arm["charphoto_metadata"])["body_model"] == "smpl" and arm["charphoto_body_model"] == "smpl"


def test_photo_pose_action(addon, clean_scene, character):
    build = _mod(addon, "scene.build")
    arm, mesh = build.build_character(character, bpy.context)
    ad = arm.animation_data
    assert ad.action is None                               # nothing overrides the NLA
    track = ad.nla_tracks[build.PHOTO_POSE]
    assert track.mute and len(track.strips) == 1
    strip = track.strips[0]
    action = strip.action
    assert action.use_fake_user and len(action.slots) == 1 and strip.action_slot == action.slots[0]
    assert action.slots[0].target_id_type == "OBJECT"
    bag = action.layers[0].strips[0].channelbag(action.slots[0])
    assert len(bag.fcurves) == 4 * 24 + 3
    dg = bpy.context.evaluated_depsgraph_get()
    bpy.context.scene.frame_set(1)
    rest = build.evaluated_vertices(mesh, dg)
    np.testing.assert_allclose(rest, build.to_blender(character.rest_verts), atol=1e-5)  # muted: rest pose
    assert build.show_photo_pose(arm, True)
    bpy.context.scene.frame_set(1)
    dg.update()
    got = build.evaluated_vertices(mesh, dg)
    ref = _numpy_pose(addon, character, character.photo_pose, character.photo_translation)
    assert np.abs(got - ref).max() < 1e-4

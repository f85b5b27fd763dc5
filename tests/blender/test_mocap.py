"""Mocap through the NLA, checked with Blender's own evaluation (frame_set + depsgraph + pose bones)
against the source skeleton's known motion (tests/fixtures/bvh_writer.py), on Blender 4.5 and 5.0."""

import importlib
import json
import struct

import bpy
import numpy as np
import pytest

import bvh_writer as W

BODY_FROM_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # (x, y, z) → (x, z, -y)
FPS = 30


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _character_from_rig(rig):
    """Fields of a small Character on the SMPL-like rig: one little box per joint, skinned to it."""
    J = len(rig.joint_names)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * 0.02
    box_faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                          [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    verts = (rig.rest_joints[:, None, :] + corners[None]).reshape(-1, 3)
    faces = (box_faces[None] + 8 * np.arange(J)[:, None, None]).reshape(-1, 3)
    idx = np.zeros((len(verts), 4), np.int32)
    idx[:, 0] = np.repeat(np.arange(J), 8)
    w = np.zeros((len(verts), 4), np.float32)
    w[:, 0] = 1
    return dict(name="Mocap Test", rest_verts=verts, faces=faces.astype(np.int32), joint_names=list(rig.joint_names),
                parents=np.asarray(rig.parents), rest_joints=rig.rest_joints, skin_indices=idx, skin_weights=w,
                joint_tails=rig.joint_tails)


def _build(addon, context):
    """The character through scene/build.py, with a photo pose (its own muted "Photo Pose" NLA track)."""
    rig = W.smpl_like_target()
    fields = _character_from_rig(rig)
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation
    fields["photo_pose"] = Rotation.from_rotvec(rng.normal(0, 0.2, (len(rig.joint_names), 3))).as_matrix()
    fields["photo_translation"] = np.zeros(3)
    character = _mod(addon, "rigging.character").Character(**fields)
    return _mod(addon, "scene.build").build_character(character, context)[0], rig


def _clips(tmp_path):
    walk = W.make_clip("cmu", pose="A", n_frames=49, fps=120, orders=("ZXY",), seed=11)
    wave = W.make_clip("mixamo", pose="T", n_frames=16, fps=24, orders=("XYZ", "YXZ"), seed=12,
                       extra=[("Prop_Sword", "mixamorig:RightHand")])
    return [(tmp_path / "walk_cmu.bvh", walk), (tmp_path / "wave_mixamo.bvh", wave)]


@pytest.fixture
def rigged(addon, clean_scene, tmp_path):
    scene = clean_scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    scene.frame_start, scene.frame_end = 1, 5
    ob, rig = _build(addon, bpy.context)
    photo = ob.animation_data.nla_tracks["Photo Pose"].strips[0].action
    # an action left active by hand must not keep overriding the NLA after mocap is applied
    ob.animation_data.action = bpy.data.actions.new("Stray")
    clips = _clips(tmp_path)
    for path, clip in clips:
        W.write_bvh(path, clip)
    return scene, ob, rig, clips, photo


def _expected_frames(clip):
    duration = (clip.rotations.shape[0] - 1) / clip.fps
    return int(np.floor(duration * FPS + 1e-3)) + 1


def test_two_clips_on_the_nla_follow_the_source(addon, rigged):
    scene, ob, rig, clips, photo = rigged
    mocap = _mod(addon, "scene.mocap")
    warnings = mocap.apply_mocap(ob, [str(p) for p, _ in clips], scene=scene)
    assert any("Prop_Sword" in w and "wave_mixamo" in w for w in warnings), warnings

    ad = ob.animation_data
    assert ad.action is None and bpy.data.actions["Stray"].use_fake_user
    # the photo pose stays its own action on its own (muted) track, below the clips
    assert [t.name for t in ad.nla_tracks] == ["Photo Pose", "walk_cmu", "wave_mixamo"]
    photo_track = ad.nla_tracks["Photo Pose"]
    assert photo_track.mute and [s.action for s in photo_track.strips] == [photo]
    tracks = list(ad.nla_tracks)[1:]
    for track, (path, clip) in zip(tracks, clips):
        assert len(track.strips) == 1
        strip = track.strips[0]
        n = _expected_frames(clip)
        assert (strip.frame_start, strip.frame_end) == (1.0, float(n))
        assert strip.action is not photo and len(strip.action.slots) == 1
        assert strip.action_slot == strip.action.slots[0]
    assert scene.frame_end >= max(_expected_frames(c) for _, c in clips)
    assert all(pb.rotation_mode == 'QUATERNION' for pb in ob.pose.bones)

    roles = W.TARGET_ROLES["smpl"]
    for k, (path, clip) in enumerate(clips):
        for t, track in enumerate(tracks):
            track.mute = t != k
        assert photo_track.mute
        Rw, Pw = clip.world()
        n = _expected_frames(clip)
        both = [r for r in clip.roles if r in roles]
        # scene frames that fall on a source frame (in between, the pure tier checks the interpolation)
        exact = [f for f in range(n) if abs(f * round(clip.fps) / FPS - round(f * round(clip.fps) / FPS)) < 1e-6]
        assert len(exact) >= 3
        for f in sorted({exact[0], exact[len(exact) // 2], exact[-1]}):
            scene.frame_set(1 + f)
            dg = bpy.context.evaluated_depsgraph_get()
            pose = ob.evaluated_get(dg).pose.bones
            i0 = round(f * round(clip.fps) / FPS)
            checked = 0
            for r in both:
                nxt = next((m for m in W.NEXT[r] if m in both), None)
                si = clip.names.index(clip.roles[r])
                pb = pose[roles[r]]
                if nxt is None:
                    tip = W.source_tip(clip, Rw, Pw, clip.roles[r])
                    if tip is None:
                        continue
                    vs = tip[i0] - Pw[i0, si]
                    vt = np.array(pb.tail) - np.array(pb.head)
                else:
                    vs = Pw[i0, clip.names.index(clip.roles[nxt])] - Pw[i0, si]
                    vt = np.array(pose[roles[nxt]].head) - np.array(pb.head)
                vt = BODY_FROM_BLENDER @ (np.array(ob.matrix_world.to_3x3()).T @ vt)
                cos = vs @ vt / np.linalg.norm(vs) / np.linalg.norm(vt)
                angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
                assert angle < 3.0, (path.name, f, r, angle)
                checked += 1
            assert checked >= 18


def test_malformed_bvh_adds_nothing(addon, rigged):
    scene, ob, rig, clips, photo = rigged
    errors = _mod(addon, "errors")
    mocap = _mod(addon, "scene.mocap")
    bad = clips[1][0].parent / "broken.bvh"
    lines = clips[1][1].text.splitlines()
    bad.write_text("\n".join(lines[:-3]) + "\n")
    actions = set(bpy.data.actions.keys())
    with pytest.raises(errors.InputError, match=r"broken\.bvh: .*truncated.*line \d+"):
        mocap.apply_mocap(ob, [str(clips[0][0]), str(bad)], scene=scene)
    assert set(bpy.data.actions.keys()) == actions
    ad = ob.animation_data
    assert [t.name for t in ad.nla_tracks] == ["Photo Pose"] and ad.action == bpy.data.actions["Stray"]
    with pytest.raises(errors.InputError, match="armature"):
        mocap.apply_mocap(None, [str(clips[0][0])], scene=scene)


def _glb_json(path):
    data = path.read_bytes()
    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF"
    chunk_len, chunk_type = struct.unpack_from("<I4s", data, 12)
    assert chunk_type == b"JSON"
    return json.loads(data[20:20 + chunk_len])


def test_glb_carries_the_clips(addon, rigged, tmp_path):
    scene, ob, rig, clips, photo = rigged
    mocap = _mod(addon, "scene.mocap")
    mocap.apply_mocap(ob, [str(p) for p, _ in clips], scene=scene)
    out = tmp_path / "character.glb"
    mesh = next(o for o in scene.objects if o.type == 'MESH')
    for o in scene.objects:
        o.select_set(o in (ob, mesh))
    bpy.context.view_layer.objects.active = ob
    bpy.ops.export_scene.gltf(filepath=str(out), export_format='GLB', use_selection=True, export_skins=True,
                              export_animations=True, export_animation_mode='NLA_TRACKS')
    gltf = _glb_json(out)
    anims = {a["name"]: a for a in gltf.get("animations", [])}
    assert {"walk_cmu", "wave_mixamo"} <= set(anims) <= {"walk_cmu", "wave_mixamo", "Photo Pose"}, list(anims)
    for path, clip in clips:
        a = anims[path.stem]
        assert len(a["channels"]) >= 20
        rot = [c for c in a["channels"] if c["target"]["path"] == "rotation"]
        assert rot
        times = gltf["accessors"][a["samplers"][rot[0]["sampler"]]["input"]]
        duration = (_expected_frames(clip) - 1) / FPS
        assert times["max"][0] - times["min"][0] == pytest.approx(duration, abs=1.5 / FPS)

"""The animated preview of a character made from a rendered photo, with test BVH clips.

The video is read back by independent decoders (Blender's own FFmpeg through a movie clip for MP4, Pillow for
WebP); the expected frame count follows from the clips' lengths; the first clip holds its first pose for a
while and then moves, so with a still camera the frames must be identical during the hold and differ after it
(the animation really plays, at the right time). The user's scene — render settings, camera, frame range,
NLA mute/solo flags, the evaluated mesh — must be the same afterwards, and no temporary data may remain.
"""

import importlib
import math
import os

import bpy
import numpy as np
import pytest
from PIL import Image

import bvh_writer as W

SCENE_FPS = 30
FPS = 15
TURNTABLE = 0.4          # s → 6 frames at 15 fps
HOLD, MOVING = 11, 10    # BVH frames (at 30 fps): the first 11 identical, then 10 moving
WAVE = 9
RES = 96


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _held_clip(path):
    """A CMU-named clip whose first HOLD frames repeat the first pose exactly (the MOTION lines copied)."""
    clip = W.make_clip("cmu", pose="A", n_frames=HOLD + MOVING, fps=SCENE_FPS, seed=5, amplitude=0.8)
    lines = clip.text.splitlines()
    first = lines.index(next(ln for ln in lines if ln.startswith("Frame Time:"))) + 1
    for i in range(1, HOLD):
        lines[first + i] = lines[first]
    path.write_text("\n".join(lines) + "\n")
    return path


def _rna_dump(struct, depth=0):
    """Every plain property of an RNA struct (and its nested non-ID structs), for before/after comparison."""
    out = {}
    for prop in struct.bl_rna.properties:
        k = prop.identifier
        if k == "rna_type" or prop.is_hidden:
            continue
        try:
            v = getattr(struct, k)
        except AttributeError:
            continue
        if prop.type == "POINTER":
            if isinstance(v, bpy.types.ID) or v is None:
                out[k] = None if v is None else v.name
            elif depth < 2:
                out[k] = _rna_dump(v, depth + 1)
        elif prop.type == "COLLECTION":
            continue
        elif getattr(prop, "is_array", False) or hasattr(v, "__len__") and not isinstance(v, str):
            out[k] = tuple(v) if not hasattr(v, "to_list") else tuple(v.to_list())
        else:
            out[k] = v
    return out


def _scene_state(scene):
    state = {"render": _rna_dump(scene.render), "display": _rna_dump(scene.display),
             "view": _rna_dump(scene.view_settings), "device": _rna_dump(scene.display_settings),
             "eevee": _rna_dump(scene.eevee), "camera": scene.camera.name if scene.camera else None,
             "world": scene.world.name if scene.world else None,
             "frames": (scene.frame_start, scene.frame_end, scene.frame_current, scene.frame_step)}
    if hasattr(scene, "cycles"):
        state["cycles"] = _rna_dump(scene.cycles)
    return state


def _counts():
    counts = {k: len(getattr(bpy.data, k)) for k in ("scenes", "objects", "meshes", "cameras", "lights", "worlds",
                                                     "materials", "movieclips", "collections", "actions")}
    counts["images"] = sum(im.type != "RENDER_RESULT" for im in bpy.data.images)   # Blender's own "Render Result"
    return counts


@pytest.fixture(scope="module")
def character(addon, rendered_photos, tmp_path_factory):
    """A character from a rendered photo in a user scene with its own settings, two clips on the NLA."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = SCENE_FPS, 1.0
    photo = next(p for p in rendered_photos if p["name"] == "a_pose_average")["photo"]
    assert bpy.ops.charphoto.add_character(filepath=str(photo), texture_size="1024") == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    mesh = next(o for o in arm.children if o.type == "MESH")
    folder = tmp_path_factory.mktemp("bvh")
    held = _held_clip(folder / "held.bvh")
    wave = W.write_bvh(folder / "wave.bvh", W.make_clip("mixamo", n_frames=WAVE, fps=SCENE_FPS, seed=6))
    _mod(addon, "scene.mocap").apply_mocap(arm, [held, wave], scene=scene)
    # the user's own state, which the preview must leave as it found it
    scene.render.engine = "CYCLES"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 640, 360, 50
    scene.render.filepath = "//my_render_"
    scene.frame_start, scene.frame_end, scene.frame_current = 3, 40, 7
    cam = bpy.data.objects.new("User Camera", bpy.data.cameras.new("User Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    tracks = arm.animation_data.nla_tracks
    tracks["held"].mute = True        # muted by the user: the preview still plays it
    tracks["wave"].is_solo = True     # soloed by the user: the preview still plays the others
    return scene, arm, mesh


def _expected_frames():
    turn = round(TURNTABLE * FPS)
    clips = [math.floor((n - 1) / SCENE_FPS * FPS + 1e-6) + 1 for n in (HOLD + MOVING, WAVE)]
    return turn, clips


def _frames(folder):
    files = sorted(f for f in os.listdir(folder) if f.startswith("frame_") and f.endswith(".png"))
    return np.stack([np.asarray(Image.open(os.path.join(folder, f)).convert("RGB"), np.float32) for f in files])


def _played_frames(path, fps):
    """The frames an animated WebP/GIF shows at ``fps``, read by Pillow (encoders merge identical consecutive
    frames into one of longer duration, so each decoded frame is repeated for its duration)."""
    out = []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            rgb = np.asarray(im.convert("RGB"), np.float32)      # loads the frame, and its duration
            repeat = im.info["duration"] * fps / 1000.0
            assert abs(repeat - round(repeat)) < 0.2, im.info["duration"]
            out += [rgb] * int(round(repeat))
    return np.stack(out)


def _evaluated(build, mesh):
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    return build.evaluated_vertices(mesh, dg)


@pytest.mark.parametrize("container", ["AUTO", "WEBP"])
def test_preview_video_plays_the_clips_and_leaves_the_scene_alone(addon, character, tmp_path, container):
    build = _mod(addon, "scene.build")
    pv = _mod(addon, "scene.preview_video")
    CharacterObjects = _mod(addon, "scene.assemble").CharacterObjects
    scene, arm, mesh = character
    tracks = arm.animation_data.nla_tracks
    flags = [(t.name, t.mute, t.is_solo) for t in tracks]
    before, counts, verts = _scene_state(scene), _counts(), _evaluated(build, mesh)
    seen = []

    res = pv.render_preview_video(CharacterObjects(arm.users_collection[0], arm, mesh), tmp_path / "preview",
                                  resolution=RES, fps=FPS, turntable_seconds=TURNTABLE, orbit_degrees_per_second=0.0,
                                  follow=False, container=container, progress=lambda f, s: seen.append(f))

    # the user's scene is exactly as it was
    assert _scene_state(scene) == before
    assert [(t.name, t.mute, t.is_solo) for t in tracks] == flags
    assert arm.data.pose_position == "POSE" and arm.animation_data.action is None
    assert _counts() == counts
    assert np.abs(_evaluated(build, mesh) - verts).max() < 1e-6
    assert seen and seen == sorted(seen) and seen[-1] <= 1.0

    turn, (n_held, n_wave) = _expected_frames()
    n = turn + n_held + n_wave
    assert res["frames"] == n
    assert [s[2] for s in res["segments"]] == [turn, n_held, n_wave]
    want = {"AUTO": pv.default_container(), "WEBP": "WEBP"}[container]
    assert res["container"] == want
    assert os.path.isfile(res["file"]) and res["file"].endswith({"MP4": ".mp4", "WEBP": ".webp", "GIF": ".gif"}[want])
    if want == "MP4":
        clip = bpy.data.movieclips.load(res["file"])        # Blender's FFmpeg decoder
        try:
            assert clip.frame_duration == n and tuple(clip.size) == (RES, RES)
        finally:
            bpy.data.movieclips.remove(clip)
    else:
        with Image.open(res["file"]) as im:
            assert im.size == (RES, RES) and im.is_animated
        played = _played_frames(res["file"], FPS)
        assert len(played) == n

    frames = _frames(res["frames_dir"])
    assert frames.shape == (n, RES, RES, 3)
    if want != "MP4":   # the video shows the rendered frames, in order (lossy WebP: small differences)
        assert np.abs(played - frames).mean(axis=(1, 2, 3)).max() < 3.0
    diff = np.abs(np.diff(frames, axis=0)).mean(axis=(1, 2, 3))      # frame k → k+1
    # turntable: the camera goes round the rest pose
    assert (diff[: turn - 1] > 0.5).all(), diff[:turn]
    # held clip, still camera: preview frame j shows BVH frame 2j; identical poses while 2j < HOLD
    held = diff[turn: turn + n_held - 1]
    still = [j for j in range(n_held - 1) if 2 * (j + 1) < HOLD]
    moving = [j for j in range(n_held - 1) if 2 * j >= HOLD - 1]
    assert still and moving
    assert (held[still] < 0.05).all(), held
    assert (held[moving] > 0.2).all(), held
    # the wave plays too, and it is not the held clip's last pose
    assert (diff[turn + n_held: n - 1] > 0.05).all(), diff[turn + n_held:]


def test_operator_poll_and_run(addon, character, tmp_path):
    op_mod = _mod(addon, "operators.preview_video")
    registered = hasattr(bpy.types, "CHARPHOTO_OT_preview_video")
    if not registered:       # until the extension registers it itself
        bpy.utils.register_class(op_mod.CHARPHOTO_OT_preview_video)
    try:
        scene, arm, mesh = character
        flags = [(t.name, t.mute, t.is_solo) for t in arm.animation_data.nla_tracks]
        bpy.context.view_layer.objects.active = None
        assert not bpy.ops.charphoto.preview_video.poll()
        bpy.context.view_layer.objects.active = mesh        # the mesh of a character is enough
        assert bpy.ops.charphoto.preview_video.poll()
        out = tmp_path / "op_preview.gif"
        assert bpy.ops.charphoto.preview_video(filepath=str(out), video_format="GIF", resolution=64, fps=8,
                                               turntable_seconds=0.25, seconds_per_clip=0.25) == {"FINISHED"}
        with Image.open(out) as im:
            assert im.size == (64, 64)
        assert len(_played_frames(out, 8)) == 2 + 2 + 2
        assert len(os.listdir(tmp_path / "op_preview_frames")) == 6
        assert [(t.name, t.mute, t.is_solo) for t in arm.animation_data.nla_tracks] == flags
    finally:
        if not registered:
            bpy.utils.unregister_class(op_mod.CHARPHOTO_OT_preview_video)

"""Animated preview: the character turning in rest pose, then performing each applied clip, seen by a
camera orbiting it slowly, saved as a video.

Everything is rendered in a temporary scene that links the character's collection, with its own camera,
ground plane, world and (for Cycles/EEVEE) light, all removed afterwards; the user's scene, its render
settings, camera and frame range are never touched. While a clip renders only its NLA track plays (every
other track muted, no solo, no active action); the rest-pose turntable uses the armature's Rest Position.
Every track's mute/solo flag, the active action and slot, and the armature's pose position are restored
afterwards, whatever happens.

Output: an MP4 (H.264) through Blender's own FFmpeg where the build has it (the PNG frames are encoded by
the sequencer of a second temporary scene), otherwise an animated WebP (or GIF where Pillow has no WebP
animation) written with Pillow. The frames are kept as PNG in ``<stem>_frames/`` beside the video
(``<stem>_frames.001/`` … when that folder already holds frames: nothing there is deleted or overwritten).
Blender's intermediate renders go to the system's temporary folder, never the user's.

Workbench (the default) renders a frame in well under a second even headless; it uses flat lighting
with cavity shading (the headless studio light renders far too dark in the bpy wheel) and Workbench's
own shadows on the ground. Cycles uses a shadow-catcher ground, a soft sun and a grey sky at low sample
counts; EEVEE works too but is slow headless (about a minute per frame on a CPU-only machine).
"""

import math
import os
import shutil
import tempfile
import time

import bpy
import numpy as np
from mathutils import Vector

from ..errors import InputError
from ..output_files import free_path
from .build import evaluated_vertices
from .video_encode import default_container, encode_mp4, encode_pillow  # noqa: F401  (default_container: the operator's)
from .video_plan import clip_tracks, frame_distance, orbit_matrix, plan_frames, smooth

PHOTO_POSE = "Photo Pose"    # the single-frame track scene/build.py adds; not a clip
ENGINES = ("WORKBENCH", "EEVEE", "CYCLES")
CONTAINERS = ("AUTO", "MP4", "WEBP", "GIF")
LENS_MM, SENSOR_MM = 50.0, 36.0
BACKGROUND = (0.86, 0.87, 0.89)
GROUND = (0.72, 0.72, 0.73)
LIGHT_DIRECTION = (0.4, 0.4, 0.8)   # Workbench: towards the light (shadow falls behind-left of a front view)
FRAME_PATTERN = "frame_{:04d}.png"


# --- the temporary set ------------------------------------------------------------------------------

class _State:
    """What the preview changes on the character, to put back afterwards."""

    def __init__(self, armature_obj):
        self.arm = armature_obj
        ad = armature_obj.animation_data
        self.ad = ad
        self.pose_position = armature_obj.data.pose_position
        self.tracks = [(t, t.mute, t.is_solo) for t in ad.nla_tracks] if ad else []
        self.action = ad.action if ad else None
        self.slot = getattr(ad, "action_slot", None) if ad else None
        self.use_nla = ad.use_nla if ad else True

    def play(self, track):
        """Only ``track`` plays (None: rest pose, nothing plays)."""
        ad = self.ad
        if track is None:
            self.arm.data.pose_position = "REST"
            return
        self.arm.data.pose_position = "POSE"
        ad.use_nla = True
        for t, _, _ in self.tracks:
            if t.is_solo:
                t.is_solo = False
        for t, _, _ in self.tracks:
            t.mute = t != track
        # Muting a track does not rebuild the depsgraph relations; re-assigning the (empty) active action
        # runs AnimData's dependency update, which does (see scene/build.show_photo_pose).
        ad.action = None

    def restore(self):
        ad = self.ad
        self.arm.data.pose_position = self.pose_position
        if ad is None:
            return
        for t, mute, _ in self.tracks:
            t.mute = mute
        for t, _, solo in self.tracks:
            if solo:
                t.is_solo = True
        ad.use_nla = self.use_nla
        ad.action = self.action
        if self.action is not None and self.slot is not None and getattr(ad, "action_slot", None) != self.slot:
            try:
                ad.action_slot = self.slot
            except (AttributeError, TypeError, RuntimeError):
                pass


def _engine_id(engine):
    if engine == "WORKBENCH":
        return "BLENDER_WORKBENCH"
    if engine == "CYCLES":
        return "CYCLES"
    return "BLENDER_EEVEE_NEXT" if bpy.app.version < (5, 0, 0) else "BLENDER_EEVEE"


def _new_material(name, colour, added):
    mat = bpy.data.materials.new(name)
    added.append((bpy.data.materials, mat))
    mat.diffuse_color = (*colour, 1.0)         # Workbench shows the viewport colour
    if bpy.app.version < (5, 0, 0):            # always node-based from 5.0 (the flag is deprecated)
        mat.use_nodes = True
    bsdf = next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
        bsdf.inputs["Roughness"].default_value = 0.9
    return mat


def _ground(scene, location, radius, engine, added):
    """A grey disc (no corners to show while the camera turns) under the character."""
    me = bpy.data.meshes.new("CharPhoto Preview Ground")
    added.append((bpy.data.meshes, me))
    a = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    ring = np.stack([np.cos(a) * radius, np.sin(a) * radius, np.zeros_like(a)], axis=1)
    me.from_pydata(ring.tolist(), [], [list(range(64))])
    me.materials.append(_new_material("CharPhoto Preview Ground", GROUND, added))
    ob = bpy.data.objects.new("CharPhoto Preview Ground", me)
    added.insert(0, (bpy.data.objects, ob))
    ob.location = location
    scene.collection.objects.link(ob)
    if engine == "CYCLES":
        ob.is_shadow_catcher = True
    elif engine == "EEVEE":          # a lit, visible floor: darker, so the sun does not burn it out
        bsdf = next((nd for nd in me.materials[0].node_tree.nodes if nd.type == "BSDF_PRINCIPLED"), None)
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (0.35, 0.35, 0.36, 1.0)
    return ob


def _setup_scene(scene, engine, resolution, fps, added):
    r = scene.render
    r.engine = _engine_id(engine)
    r.resolution_x = r.resolution_y = int(resolution)
    r.resolution_percentage = 100
    r.fps, r.fps_base = int(fps), 1.0
    r.film_transparent = False
    r.use_compositing = False
    r.use_sequencer = False
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    scene.display_settings.display_device = "sRGB"
    scene.view_settings.view_transform = "Standard"     # texture colours as painted, no filmic curve
    scene.view_settings.look = "None"
    world = bpy.data.worlds.new("CharPhoto Preview World")
    added.append((bpy.data.worlds, world))
    world.color = BACKGROUND
    scene.world = world
    if engine == "WORKBENCH":
        sh = scene.display.shading
        sh.light = "FLAT"
        sh.color_type = "TEXTURE"
        sh.show_cavity = True
        sh.cavity_type = "BOTH"
        sh.show_shadows = True
        sh.shadow_intensity = 0.45
        scene.display.shadow_focus = 0.3
        scene.display.light_direction = LIGHT_DIRECTION
        scene.display.render_aa = "FXAA"
        return
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    bg.inputs["Color"].default_value = (*BACKGROUND, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    sun_data = bpy.data.lights.new("CharPhoto Preview Sun", "SUN")
    added.append((bpy.data.lights, sun_data))
    sun_data.energy = 2.5
    sun_data.angle = math.radians(12.0)            # soft shadow edge
    sun = bpy.data.objects.new("CharPhoto Preview Sun", sun_data)
    added.insert(0, (bpy.data.objects, sun))
    sun.rotation_euler = Vector(LIGHT_DIRECTION).to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)
    if engine == "CYCLES":
        c = scene.cycles
        c.samples = 16
        c.use_adaptive_sampling = True
        c.use_denoising = True
        c.max_bounces = 4
        c.device = "CPU"
    else:
        ee = scene.eevee
        for name, value in (("taa_render_samples", 8), ("use_shadows", True)):
            if hasattr(ee, name):
                setattr(ee, name, value)


def _bbox(mesh_obj, depsgraph):
    co = evaluated_vertices(mesh_obj, depsgraph)
    return co.min(axis=0), co.max(axis=0)


def _scene_frame(t):
    """The scene frame shown for NLA time ``t`` (nearest: the render below takes whole frames)."""
    return int(math.floor(t + 0.5))


def _render_frame(scene, frame, path):
    """Render ``scene`` at ``frame`` into ``path`` (PNG).

    ``render.render(write_still=True, scene=...)`` evaluates the animation at the *context* scene's frame,
    not at the given scene's, so a one-frame animation render of the temporary scene is used instead.
    """
    scene.frame_start = scene.frame_end = frame
    scene.frame_current = frame
    folder = tempfile.mkdtemp(prefix="charphoto-frame-")  # Blender names the file: render it aside, then move
    try:
        scene.render.filepath = os.path.join(folder, "render_")
        bpy.ops.render.render(animation=True, scene=scene.name)
        made = os.path.join(folder, f"render_{frame:04d}.png")
        if not os.path.isfile(made):
            raise InputError(f"Blender rendered no frame into {folder} (is the temporary folder writable?).")
        shutil.move(made, path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# --- entry point -----------------------------------------------------------------------------------

def render_preview_video(character_objects, out_path_stem, *, resolution=480, seconds_per_clip=None,
                         turntable_seconds=2.0, fps=24, engine="WORKBENCH", progress=None,
                         orbit_degrees_per_second=20.0, follow=True, container="AUTO"):
    """Render the preview video of a built character; returns
    ``dict(file, frames, frames_dir, seconds_per_frame, container, segments)``.

    Synchronous; ``progress(fraction, stage)`` is called after each step (it may raise CancelledError to
    stop: the scene is then restored and the temporary data removed). See ``preview_video_steps``.
    """
    steps = preview_video_steps(character_objects, out_path_stem, resolution=resolution,
                                seconds_per_clip=seconds_per_clip, turntable_seconds=turntable_seconds, fps=fps,
                                engine=engine, orbit_degrees_per_second=orbit_degrees_per_second, follow=follow,
                                container=container)
    try:
        while True:
            fraction, stage = next(steps)
            if progress:
                progress(fraction, stage)
    except StopIteration as done:
        return done.value
    finally:
        steps.close()


def preview_video_steps(character_objects, out_path_stem, *, resolution=480, seconds_per_clip=None,
                        turntable_seconds=2.0, fps=24, engine="WORKBENCH", orbit_degrees_per_second=20.0,
                        follow=True, container="AUTO"):
    """The preview as a generator of (fraction, stage) after each step, returning the result dict (see
    ``render_preview_video``): a modal operator renders a frame per timer event and cancels with
    ``close()``, which restores the character and removes the temporary scene.

    The camera orbits at ``orbit_degrees_per_second`` during the clips (a full turn during the turntable) and,
    with ``follow``, follows the body's smoothed centre; otherwise it looks at each segment's overall centre.

    ``character_objects``: a ``scene.assemble.CharacterObjects`` (collection, armature, mesh). The video is
    ``out_path_stem`` + ``.mp4`` / ``.webp`` / ``.gif`` (``container``: AUTO picks MP4 where Blender has FFmpeg),
    the frames ``<out_path_stem>_frames/frame_0001.png`` …. ``segments``: (name, first index, frame count).
    """
    arm, mesh = character_objects.armature, character_objects.mesh
    if arm is None or arm.type != "ARMATURE" or mesh is None or mesh.type != "MESH":
        raise InputError("Select a character (its armature and skinned mesh) to render a preview video of.")
    engine = str(engine).upper()
    if engine not in ENGINES:
        raise InputError(f"Unknown render engine '{engine}' (use one of {', '.join(ENGINES)}).")
    container = str(container).upper()
    if container not in CONTAINERS:
        raise InputError(f"Unknown video format '{container}' (use one of {', '.join(CONTAINERS)}).")
    if container == "AUTO":
        container = default_container()
    if container == "MP4" and not bpy.app.build_options.codec_ffmpeg:
        raise InputError("This Blender build has no FFmpeg; write the preview as WebP or GIF instead.")
    resolution, fps = int(resolution), int(fps)
    if resolution < 16 or fps < 1:
        raise InputError("The preview needs a resolution of at least 16 px and at least 1 frame per second.")
    if container == "MP4":
        resolution += resolution % 2          # H.264 needs even sizes
    ad = arm.animation_data
    if ad is not None and ad.use_tweak_mode:
        raise InputError("Leave the NLA tweak mode of the character before rendering a preview video.")

    user_scene = bpy.context.scene
    scene_fps = user_scene.render.fps / user_scene.render.fps_base
    clips = clip_tracks(arm)
    seg, times, angles = plan_frames([(a, b) for _, a, b in clips], scene_fps, fps=fps,
                                     turntable_seconds=turntable_seconds, seconds_per_clip=seconds_per_clip,
                                     orbit_degrees_per_second=orbit_degrees_per_second,
                                     start_frame=user_scene.frame_start)
    n = len(seg)
    if n == 0:
        raise InputError("Nothing to render: the turntable has no length and the character has no clips.")
    names = ["Turntable"] + [t.name for t, _, _ in clips]
    segments = [(names[k], int(np.argmax(seg == k)), int(np.sum(seg == k))) for k in range(len(names))
                if np.any(seg == k)]

    ext = {"MP4": ".mp4", "WEBP": ".webp", "GIF": ".gif"}[container]
    out_path = os.path.abspath(bpy.path.abspath(str(out_path_stem)))
    if out_path.lower().endswith(ext):
        out_path = out_path[: -len(ext)]
    frames_dir = out_path + "_frames"
    out_path += ext
    # frames already there are the user's (an earlier preview they kept): a new folder, never deleted frames
    if os.path.isdir(frames_dir) and any(f.startswith("frame_") for f in os.listdir(frames_dir)):
        frames_dir = free_path(frames_dir)
    os.makedirs(frames_dir, exist_ok=True)

    state = _State(arm)
    added = []              # (bpy.data collection, ID) to remove afterwards, objects first
    scene = bpy.data.scenes.new("CharPhoto Preview Video")
    added.append((bpy.data.scenes, scene))
    t_render = 0.0
    try:
        coll = character_objects.collection
        if coll is None or coll.name not in bpy.data.collections:
            coll = next((c for c in arm.users_collection if c.name in bpy.data.collections), None)
        if coll is not None:
            scene.collection.children.link(coll)
        else:                          # the character lives in a scene's own collection
            for ob in {arm, mesh, *arm.children}:
                scene.collection.objects.link(ob)
        _setup_scene(scene, engine, resolution, fps, added)

        # framing: the character's extent at sampled frames of each segment; the camera looks at the
        # (smoothed) centre of the body, or at the segment's overall centre without ``follow``
        fov = 2.0 * math.atan(SENSOR_MM / (2.0 * LENS_MM))
        samples = []
        for k in range(len(names)):
            idx = np.flatnonzero(seg == k)
            if len(idx) == 0:
                samples.append(None)
                continue
            state.play(clips[k - 1][0] if k else None)
            pick = np.unique(np.linspace(0, len(idx) - 1, min(len(idx), 2 + len(idx) // 4)).round().astype(int))
            boxes = []
            for i in idx[pick]:
                scene.frame_set(_scene_frame(times[i]))
                boxes.append(_bbox(mesh, scene.view_layers[0].depsgraph))
            samples.append((idx, pick, np.array(boxes)))        # boxes: S×2×3
            yield 0.05 * (k + 1) / len(names), "Framing the preview"
        all_boxes = np.concatenate([b for _, _, b in filter(None, samples)])
        ground_z = float(all_boxes[:, 0, 2].min())
        top_z = float(all_boxes[:, 1, 2].max())
        centres = np.zeros((n, 3))
        distance = np.zeros(n)
        for k, sample in enumerate(samples):
            if sample is None:
                continue
            idx, pick, boxes = sample
            mid = boxes.mean(axis=1)[:, :2]                       # S×2 body centres
            if follow and len(pick) > 1:
                path = np.stack([np.interp(np.arange(len(idx)), pick, mid[:, c]) for c in (0, 1)], axis=1)
                path = smooth(path, max(1, fps // 3))
            else:
                lo, hi = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
                path = np.repeat(((lo[:2] + hi[:2]) / 2.0)[None], len(idx), axis=0)
            # farthest box corner from the camera's axis at each sampled frame
            corners = np.stack([boxes[:, [0, 0, 1, 1], 0], boxes[:, [0, 1, 0, 1], 1]], axis=-1)
            radius = float(np.linalg.norm(corners - path[pick][:, None], axis=-1).max())
            height = float(boxes[:, 1, 2].max()) - ground_z
            centres[idx, :2] = path
            centres[idx, 2] = ground_z + 0.5 * height
            distance[idx] = frame_distance(radius, height, fov)
        span = float(np.max(all_boxes[:, 1, :2].max(axis=0) - all_boxes[:, 0, :2].min(axis=0)))
        ground_centre = (all_boxes[:, 0, :2].min(axis=0) + all_boxes[:, 1, :2].max(axis=0)) / 2.0
        _ground(scene, (*ground_centre, ground_z - 1e-3), span / 2.0 + 2.0 * float(distance.max()),
                         engine, added)
        cam_data = bpy.data.cameras.new("CharPhoto Preview Camera")
        added.append((bpy.data.cameras, cam_data))
        cam_data.lens, cam_data.sensor_width, cam_data.sensor_fit = LENS_MM, SENSOR_MM, "HORIZONTAL"
        cam_data.clip_start = 0.05
        cam_data.clip_end = 4.0 * (span + float(distance.max()) + top_z - ground_z) + 10.0
        cam = bpy.data.objects.new("CharPhoto Preview Camera", cam_data)
        added.insert(0, (bpy.data.objects, cam))
        scene.collection.objects.link(cam)
        scene.camera = cam

        paths = []
        current = None
        for i in range(n):
            k = int(seg[i])
            if k != current:
                state.play(clips[k - 1][0] if k else None)
                current = k
            cam.matrix_world = orbit_matrix(centres[i], float(distance[i]), float(angles[i]))
            path = os.path.join(frames_dir, FRAME_PATTERN.format(i + 1))
            t0 = time.perf_counter()
            _render_frame(scene, _scene_frame(times[i]), path)
            t_render += time.perf_counter() - t0
            paths.append(path)
            yield 0.05 + 0.9 * (i + 1) / n, f"Rendered frame {i + 1} of {n}"
        yield 0.96, "Writing the video"
        if container == "MP4":
            encode_mp4(paths, out_path, fps, resolution, added)
        else:
            encode_pillow(paths, out_path, fps, container)
    finally:
        state.restore()
        for data, idb in added:
            try:
                data.remove(idb)
            except (ReferenceError, RuntimeError):
                pass
        bpy.context.view_layer.update()
    return dict(file=out_path, frames=n, frames_dir=frames_dir, seconds_per_frame=t_render / n,
                container=container, segments=segments)

"""The preview video's plan (numpy, no scene changes): which NLA tracks hold clips, the frames of the turntable
and of each clip, the camera's distance, smoothing and orbit."""

import math

import numpy as np
from mathutils import Matrix, Vector

PHOTO_POSE = "Photo Pose"    # the single-frame track scene/build.py adds; not a clip


def clip_tracks(armature_obj):
    """[(track, first frame, last frame)] for every NLA track holding a clip (the photo pose excluded)."""
    ad = armature_obj.animation_data
    out = []
    for track in (ad.nla_tracks if ad else ()):
        strips = [s for s in track.strips if s.action is not None]
        if track.name == PHOTO_POSE or not strips:
            continue
        out.append((track, min(s.frame_start for s in strips), max(s.frame_end for s in strips)))
    return out


def plan_frames(clips, scene_fps, *, fps=24, turntable_seconds=2.0, seconds_per_clip=None,
                orbit_degrees_per_second=20.0, start_frame=1):
    """The preview's frames: (segment index per frame, NLA time per frame, camera angle per frame in degrees).

    Segment 0 is the rest-pose turntable (one full turn in ``turntable_seconds``); segment k ≥ 1 plays
    clip k-1, given as (first frame, last frame) in the scene's frames at ``scene_fps``, in real time at the
    preview's ``fps``: its whole length (last frame included) or ``seconds_per_clip`` (looped when longer than
    the clip). The camera keeps orbiting at ``orbit_degrees_per_second`` during the clips.
    """
    n_turn = max(0, int(round(turntable_seconds * fps)))
    seg = [np.zeros(n_turn, np.int64)]
    times = [np.full(n_turn, float(start_frame))]
    steps = [np.full(n_turn, 360.0 / max(n_turn, 1))]
    for k, (first, last) in enumerate(clips, start=1):
        length = max(0.0, float(last) - float(first))           # scene frames
        if seconds_per_clip is None:
            n = int(math.floor(length / scene_fps * fps + 1e-6)) + 1
        else:
            n = max(1, int(round(seconds_per_clip * fps)))
        t = np.arange(n) * (scene_fps / fps)                    # scene frames after the clip's start
        if length > 0:
            t = np.where(t > length + 1e-6, np.mod(t, length), t)
        else:
            t = np.zeros(n)
        seg.append(np.full(n, k, np.int64))
        times.append(first + t)
        steps.append(np.full(n, orbit_degrees_per_second / fps))
    seg, times, steps = (np.concatenate(a) for a in (seg, times, steps))
    angles = np.concatenate([[0.0], np.cumsum(steps)[:-1]]) if len(steps) else steps
    return seg, times, angles


def frame_distance(radius, height, fov):
    """Distance of a perspective camera (field of view ``fov``) orbiting a vertical axis that keeps a body of
    ``height`` whose points lie within ``radius`` of the axis in view from every side."""
    half = 1.1 * max(height / 2.0, radius)
    return half / math.tan(fov / 2.0) + radius


def smooth(values, window):
    """Moving average along axis 0 (edge values repeated), same length."""
    window = int(window)
    if window <= 1 or len(values) < 2:
        return np.asarray(values, np.float64)
    pad = window // 2
    v = np.pad(np.asarray(values, np.float64), ((pad, window - 1 - pad),) + ((0, 0),) * (np.ndim(values) - 1),
               mode="edge")
    c = np.cumsum(np.concatenate([np.zeros((1,) + v.shape[1:]), v]), axis=0)
    return (c[window:] - c[:-window]) / window


def orbit_matrix(target, distance, angle_deg, elevation_deg=10.0):
    """World matrix of a camera at ``angle_deg`` around +Z (0 = in front, on -Y) looking at ``target``."""
    a, e = math.radians(angle_deg), math.radians(elevation_deg)
    offset = Vector((math.sin(a) * math.cos(e), -math.cos(a) * math.cos(e), math.sin(e))) * distance
    loc = Vector(target.tolist()) + offset
    rot = (-offset).to_track_quat("-Z", "Y").to_matrix().to_4x4()
    return Matrix.Translation(loc) @ rot

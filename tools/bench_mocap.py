"""Benchmark: 1000-frame BVH clips (fingers included) retargeted onto the built-in rig (104 bones, fingers)
and written as keys (target ≤ 3 s per clip), and onto a 24-bone SMPL-like rig.

Run: .venv/bin/python tools/bench_mocap.py   (or .venv52/bin/python, .venv53/bin/python; prints one line per rig and clip)
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))
PKG = "character_from_photo"
core_package.install()

import bpy  # noqa: E402

import bvh_writer as W  # noqa: E402
from character_from_photo.rigging.motion import bvh, retarget  # noqa: E402
from character_from_photo.scene import mocap  # noqa: E402

BODY_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def build_armature(rig, name):
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bones = []
    for j, n in enumerate(rig.joint_names):
        b = arm.edit_bones.new(n)
        b.head = BODY_TO_BLENDER @ rig.rest_joints[j]
        tail = rig.joint_tails[j]
        b.tail = BODY_TO_BLENDER @ (tail if np.linalg.norm(tail - rig.rest_joints[j]) > 1e-4
                                    else rig.rest_joints[j] + [0, 0.05, 0])
        if rig.parents[j] >= 0:
            b.parent = bones[rig.parents[j]]
        bones.append(b)
    bpy.ops.object.mode_set(mode='OBJECT')
    return ob


def main():
    rigs = [("built-in (Anny)", W.builtin_target()), ("SMPL-like", W.smpl_like_target())]
    tmp = Path(tempfile.mkdtemp(prefix="bench-mocap-"))
    clips = []
    for naming, label in (("mixamo", "Mixamo with fingers"), ("cmu", "CMU with its finger bones")):
        clip = W.make_clip(naming, pose="T", n_frames=1000, fps=120, orders=("ZXY",), seed=1)
        clips.append((label, W.write_bvh(tmp / f"long_{naming}.bvh", clip), clip))
    print(f"Blender {bpy.app.version_string}; clips: 1000 frames at 120 fps, keyed at 120 fps")
    for rig_label, rig in rigs:
        for clip_label, path, clip in clips:
            bpy.ops.wm.read_homefile(use_empty=True)
            scene = bpy.context.scene
            scene.render.fps, scene.render.fps_base = 120, 1.0
            ob = build_armature(rig, rig_label)
            t0 = time.perf_counter()
            parsed = bvh.load_bvh(path)
            t1 = time.perf_counter()
            skel = mocap.armature_skeleton(ob)[0]
            res = retarget.retarget(parsed, skel, fps=120)
            t2 = time.perf_counter()
            bpy.ops.wm.read_homefile(use_empty=True)
            scene = bpy.context.scene
            scene.render.fps, scene.render.fps_base = 120, 1.0
            ob = build_armature(rig, rig_label)
            t3 = time.perf_counter()
            mocap.apply_mocap(ob, [str(path)], scene=scene)
            t4 = time.perf_counter()
            strip = ob.animation_data.nla_tracks[0].strips[0]
            n_curves = sum(len(bag.fcurves) for layer in strip.action.layers for s in layer.strips
                           for bag in s.channelbags)
            frames = int(strip.frame_end - strip.frame_start + 1)
            fingers = sum(r.split(".")[0].rstrip("0123") in ("thumb", "index", "middle", "ring", "pinky")
                          for r in res.roles)
            print(f"{rig_label}, {len(rig.joint_names)} bones; {clip_label} ({len(clip.names)} joints, "
                  f"{fingers} finger roles): parse {t1 - t0:.2f} s, retarget {t2 - t1:.2f} s; "
                  f"apply_mocap {frames} frames, {n_curves} F-curves, {n_curves * frames} keys: {t4 - t3:.2f} s "
                  "(target <= 3 s)")


if __name__ == "__main__":
    main()

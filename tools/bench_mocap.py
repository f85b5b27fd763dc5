"""Benchmark: a 1000-frame BVH retargeted onto a 24–60 bone rig and written as keys (target ≤ 3 s).

Run: .venv/bin/python tools/bench_mocap.py   (or .venv45/bin/python; prints one line per rig)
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
    rigs = [("SMPL-like", W.smpl_like_target())]
    try:
        rigs.append(("MPFB2 game_engine", W.mpfb_target("game_engine")))
    except Exception as err:  # anny package not installed in this environment
        print(f"(skipping the 53-bone rig: {err})")
    clip = W.make_clip("cmu", pose="T", n_frames=1000, fps=120, orders=("ZXY",), seed=1)
    tmp = Path(tempfile.mkdtemp(prefix="bench-mocap-"))
    path = W.write_bvh(tmp / "long_walk.bvh", clip)
    print(f"Blender {bpy.app.version_string}; clip: {clip.rotations.shape[0]} frames, {len(clip.names)} joints, "
          "120 fps, keyed at 120 fps")
    for label, rig in rigs:
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        scene.render.fps, scene.render.fps_base = 120, 1.0
        ob = build_armature(rig, label)
        t0 = time.perf_counter()
        mocap.apply_mocap(ob, [str(path)], scene=scene)
        dt = time.perf_counter() - t0
        strip = ob.animation_data.nla_tracks[0].strips[0]
        n_curves = sum(len(bag.fcurves) for layer in strip.action.layers for s in layer.strips
                       for bag in s.channelbags)
        keys = n_curves * int(strip.frame_end - strip.frame_start + 1)
        print(f"{label}: {len(rig.joint_names)} bones, {int(strip.frame_end - strip.frame_start + 1)} frames, "
              f"{n_curves} F-curves, {keys} keys: {dt:.2f} s (parse + retarget + keys; target <= 3 s)")


if __name__ == "__main__":
    main()

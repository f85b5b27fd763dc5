"""Benchmark: the Rigify controls on request (scene/rigify.py): Blender's Rigify generation alone and the whole
add_rigify_controls (metarig fit, generation, extra deform bones, weights, constraints), on the Anny body.

Run: .venv/bin/python tools/bench_rigify.py   (or .venv52/bin/python, .venv53/bin/python); prints seconds.
"""

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "blender"))
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))

import conftest  # noqa: E402  (Blender's user folders in a temporary place, the extension enabled as installed)
import bpy  # noqa: E402
import test_rigify  # noqa: E402  (its test character: Anny in the A-pose with the face bones)


def main():
    addon = conftest._enable_extension()
    ch = test_rigify._character(addon)
    bpy.ops.wm.read_homefile(use_empty=True)
    arm, mesh = test_rigify._mod(addon, "scene.build").build_character(ch, bpy.context)
    rigify = test_rigify._mod(addon, "scene.rigify")
    t0 = time.perf_counter()
    _, notes, generation = rigify.add_rigify_controls(ch, arm, mesh, bpy.context)
    total = time.perf_counter() - t0
    print(f"Blender {bpy.app.version_string}: Rigify generation {generation:.2f} s; "
          f"Rigify controls in all {total:.2f} s ({len(ch.joint_names)} bones){'; ' + notes[0] if notes else ''}")


if __name__ == "__main__":
    main()

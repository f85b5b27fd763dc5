#!/usr/bin/env python3
"""Benchmark the whole job on the built-in path: a 1024×1024 photo to .blend + .glb (target ≤ 20 s).

    .venv/bin/python tools/bench_job.py [--photo PHOTO] [--repeat 2]

Runs the shipped batch (tools/charphoto) as a user would, prints each stage's seconds from report.json,
the batch process's wall time and its peak memory.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo", help="default: the rendered 1024×1024 test photo a_pose_average")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    photo = args.photo
    if photo is None:
        from photo_fixture import render_photos

        photo = os.path.join(render_photos(), "a_pose_average", "photo.png")
    for i in range(args.repeat):
        out = tempfile.mkdtemp(prefix="charphoto-bench-")
        t0 = time.perf_counter()
        proc = subprocess.run([os.path.join(ROOT, "tools", "charphoto"), "--input", photo, "--output", out,
                               "--format", "blend,glb", "--no-preview"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stdout[-2000:], proc.stderr[-2000:])
            return 1
        stem = os.path.splitext(os.path.basename(photo))[0]
        with open(os.path.join(out, stem, "report.json")) as f:
            report = json.load(f)
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(f"run {i + 1}: {os.path.basename(photo)} → .blend + .glb")
        for stage, sec in report["seconds"].items():
            print(f"  {stage:<28} {sec:7.2f} s")
        print(f"  {'pipeline + build (report)':<28} {report['total_seconds']:7.2f} s")
        print(f"  {'batch process wall':<28} {wall:7.2f} s  (includes bpy start-up and extension import)")
        print(f"  peak memory of the batch process: {peak:.0f} MiB; {report['vertices']} vertices, "
              f"{report['faces']} faces, {report['bones']} bones, texture {report['texture_size']}²")
    return 0


if __name__ == "__main__":
    sys.exit(main())

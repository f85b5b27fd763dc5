"""Farm sizing: what one farm task costs for chunks of 1, 4 and 8 photos, Blender's start-up included, and
what that projects to for 10,000 photos on 1, 10 and 100 nodes.

    .venv/bin/python tools/bench_farm.py [--sizes 1,4,8] [--chunk 16] [batch options, e.g. --texture 1024]

Each size runs ``farm task`` on a plan of copies of one rendered test photo, in a temporary folder, and
reads the CPU time of the task and its children (wall time on a shared machine is mostly other people's load).
A straight line through (photos, CPU s) gives the per-task start-up and the per-photo cost; the projection
assumes one task at a time per node, photos / chunk tasks, and as many waves as tasks / nodes rounds up to.
"""

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))


def _task_cost(photo, n, batch_args, base):
    src, out = os.path.join(base, f"in{n}"), os.path.join(base, f"out{n}")
    os.makedirs(src)
    for i in range(n):
        shutil.copyfile(photo, os.path.join(src, f"p{i}.png"))
    farm = [sys.executable, os.path.join(ROOT, "farm")]
    subprocess.run(farm + ["plan", "--input", src, "--output", out, "--chunk", str(n), *batch_args], check=True,
                   capture_output=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(farm + ["task", "--output", out, "--chunk", "0"], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    done = sum(os.path.isfile(os.path.join(out, f"p{i}", "report.json")) for i in range(n))
    if done != n:
        raise SystemExit(f"bench_farm: only {done} of {n} photos were built; see {out}/.farm/logs")
    return wall, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="1,4,8")
    ap.add_argument("--chunk", type=int, default=16, help="the chunk size to project with")
    ap.add_argument("--photos", type=int, default=10000)
    args, batch_args = ap.parse_known_args()
    from photo_fixture import load_photos, render_photos

    photo = next(i["photo"] for i in load_photos(render_photos()) if i["name"] == "a_pose_average")
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-farm-") as base:
        for n in sizes:
            wall, cpu = _task_cost(photo, n, batch_args, base)
            rows.append((n, wall, cpu))
            print(f"chunk {n:3d}: wall {wall:7.1f} s ({wall / n:5.1f} s a photo), CPU {cpu:7.1f} s "
                  f"({cpu / n:5.1f} s a photo), load {os.getloadavg()[0]:.1f}", flush=True)
    xs, ys = [r[0] for r in rows], [r[2] for r in rows]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    start = my - slope * mx
    print(f"per task (Blender start-up, first-photo warm-up): {start:.1f} CPU-s; per photo: {slope:.1f} CPU-s")
    tasks = math.ceil(args.photos / args.chunk)
    task_s = start + args.chunk * slope
    for nodes in (1, 10, 100):
        waves = math.ceil(tasks / nodes)
        print(f"{args.photos} photos, chunk {args.chunk}, {nodes:3d} node(s): {tasks} tasks in {waves} wave(s) of "
              f"{task_s:.0f} s = {waves * task_s / 3600:.2f} h")
    print(json.dumps({"sizes": rows, "start_cpu_s": round(start, 2), "photo_cpu_s": round(slope, 2)}))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Benchmark of the self-check (inference/quality.assess; target ≤ 0.5 s per character, photo checks included).

    .venv/bin/python tools/bench_quality.py [--photo PHOTO] [--repeat 7]

Builds the character of a photo once (default: the rendered fixture photo a_pose_average; the built-in path, no
texture), then times ``assess`` on the character as the pipeline hands it over. Prints the vertex count, the best
and median time, the best CPU time of the process (which other jobs on a shared machine do not inflate; run with
OPENBLAS_NUM_THREADS=1 for one core's), and the verdict.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)

sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    core_package.install()
    from character_from_photo.inference.builtin import path as builtin_path
    from character_from_photo.inference.checks import quality
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo

    path = args.photo
    if path is None:
        from photo_fixture import render_photos

        path = os.path.join(render_photos(), "a_pose_average", "photo.png")
    photo = load_photo(path)
    person = detect_person(photo)
    rec = builtin_path.reconstruct_builtin(photo, person, {"texture": False})
    ch = builtin_path.character_from_builtin(rec)

    def run():
        return quality.assess(ch, mask=person.mask, landmarks2d=person.landmarks2d, visibility=person.visibility,
                              fit_numbers=rec.numbers, estimated=person.estimated, photo=photo.rgb,
                              world=person.world)

    q = run()  # warm-up (imports, the raster's first call)
    times, cpu = [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        run()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    print(f"{os.path.basename(path)}: {ch.n_verts} vertices, {len(ch.faces)} faces, {ch.n_joints} bones; "
          f"self-check best {min(times):.3f} s, median {statistics.median(times):.3f} s (CPU best {min(cpu):.3f} s: "
          f"on a shared machine the wall time waits for a core); verdict {q['verdict']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark of the built-in path's fit and surface stages on a 1024×1024 photo (target: fit + surface ≤ 5 s).

Run:  .venv/bin/python tools/bench_builtin.py [--photo PATH] [--repeat 3]

Without ``--photo`` it uses the fixture's 1024×1024 rendered photo ``a_pose_average`` (rendering it with Blender in
a subprocess when it is not cached). Prints the one-off costs (Anny load + the fit's precomputed keypoint/blend-shape
tables, once per Blender session) apart from the per-photo stages: person stage (issue 3's, for reference), fit,
surface (with the limb refinement and second surface pass), texture.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools"))
from preview_builtin import _package_alias  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    _package_alias()
    from character_from_photo.inference.builtin import fit as body_fit
    from character_from_photo.inference.builtin.path import reconstruct_builtin
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo
    from character_from_photo.rigging.body.anny import load_anny

    path = args.photo
    if not path:
        sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))
        import photo_fixture

        items = photo_fixture.load_photos(photo_fixture.render_photos())
        path = next(it["photo"] for it in items if it["name"] == "a_pose_average")
    photo = load_photo(path)
    print(f"photo: {os.path.basename(os.path.dirname(path))}/{os.path.basename(path)} {photo.width}×{photo.height}")

    t = time.perf_counter()
    model = load_anny()
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    body_fit.fit_evaluator(model)
    t_pre = time.perf_counter() - t
    print(f"one-off: Anny load {t_load:.2f} s, fit tables {t_pre:.2f} s")

    rows = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        person = detect_person(photo)
        t1 = time.perf_counter()
        # the real entry point, so every step it runs (fit, surface, limb refinement, re-surface) is timed
        rec = reconstruct_builtin(photo, person, {"model": model})
        n = rec.numbers
        rows.append((t1 - t0, n["fit_seconds"], n["surface_seconds"], n["texture_seconds"]))
    rows = np.array(rows)
    best = rows.min(axis=0)
    med = np.median(rows, axis=0)
    for label, i in (("person stage", 0), ("fit", 1), ("surface + limbs", 2), ("texture", 3)):
        print(f"{label:16s} median {med[i]:.2f} s  best {best[i]:.2f} s")
    fs = rows[:, 1] + rows[:, 2]
    print(f"fit + surface: median {np.median(fs):.2f} s, best {fs.min():.2f} s (target ≤ 5 s) -> "
          f"{'OK' if np.median(fs) <= 5.0 else 'OVER'}")
    print(f"fit numbers: reproj {n['reproj_pct']:.2f}% of height, body IoU {n['body_iou']:.3f}, "
          f"surface IoU {n['silhouette_iou']:.3f}")


if __name__ == "__main__":
    main()

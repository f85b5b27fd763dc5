#!/usr/bin/env python3
"""Choose the self-check's verdict thresholds against people's ratings, and say how well they hold on photos left out.

    .venv/bin/python tools/calibrate_verdict.py OUT [--ratings ../shared/photos/RATINGS.md] [--override MINE.md]
                                               [--folds loo|K] [--penalty 3] [--checks NAME ...]

``OUT`` is a contact sheet's folder (``tools/contact_sheet.py``): ``OUT/results/<stem>/report.json``. A rating is
keep, fix-up or reject (RATINGS.md's table: photo, …, rating, …); ``--override`` is a table of the same form whose
rows replace those photos' ratings (one's own look at characters that changed). keep ↔ good, fix-up ↔ usable,
reject ↔ poor.

The rule is the self-check's own: the verdict is the worst grade of its checks. The geometric checks keep their
limits (``tuning.LIMITS``); each check named in ``CALIBRATED`` gets two thresholds, one below which (or above,
for a "min" check) it grades ``usable`` and one for ``poor``, either of which may be off. They are chosen
best-first (each step the one change that raises the score most) on agreement minus ``penalty`` × (rejects
called good + keeps called poor), among the midpoints between the photos' values; of equally good thresholds the
middle one is taken (the widest margin), and "off" wins a tie (fewer checks). Cross-validation: every fold's thresholds are chosen without its held-out photos, and
only the held-out verdicts are counted. Last, the thresholds chosen on all photos are printed for
``inference/checks/tuning.py``.
"""

import argparse
import itertools
import json
import os
import re
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VERDICTS = ("poor", "usable", "good")
RATING_VERDICT = {"keep": "good", "fix-up": "usable", "reject": "poor"}
# check → direction: "max" (a value above the threshold is worse) or "min" (below is worse)
CALIBRATED = {
    "back_colour_pct": "max", "back_excess_pct": "max", "foreign_colour_pct": "max", "front_colour_de": "max", "face_colour_de": "max",
    "skin_hue_off_deg": "max", "legs_split_pct": "max", "legs_joined_pct": "max", "hem_offset_pct": "max",
    "hip_bulge": "max", "limb_visibility": "min", "facing_deg": "max", "leg_extension": "min",
    "person_height_px": "min", "face_found": "min", "hand_face_dist": "min", "facing_unfaced_deg": "max",
}


def read_ratings(path):
    """{photo file name (may hold '…'): rating} from a markdown table with a 'photo' and a 'rating' column."""
    out, cols = {}, None
    for line in open(path, encoding="utf-8"):
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cols is None and "photo" in cells and "rating" in cells:
            cols = cells.index("photo"), cells.index("rating")
        elif cols and cells[cols[1]] in RATING_VERDICT:
            out[cells[cols[0]]] = cells[cols[1]]
    return out


def match(name, stems):
    """The stem a ratings row names: exact, or with '…' standing for any run of characters."""
    pattern = re.compile("^" + ".*".join(re.escape(p) for p in os.path.splitext(name)[0].split("…")) + "$")
    hits = [s for s in stems if pattern.match(s)]
    return hits[0] if len(hits) == 1 else None


def load(out_dir, ratings):
    results = os.path.join(out_dir, "results")
    stems = sorted(d for d in os.listdir(results) if os.path.isfile(os.path.join(results, d, "report.json")))
    rows = []
    for name, rating in ratings.items():
        stem = match(name, stems)
        if stem is None:
            print(f"no result for {name}", file=sys.stderr)
            continue
        q = json.load(open(os.path.join(results, stem, "report.json")))["quality"]
        base = [c["grade"] for n, c in q["checks"].items() if n not in CALIBRATED and c.get("grade")]
        base = min(base, key=VERDICTS.index) if base else "good"
        if q["numbers"].get("estimated_parts"):
            base = "usable" if base == "good" else base
        rows.append({"stem": stem, "rating": rating, "base": base,
                     "x": {k: q["numbers"].get(k) for k in CALIBRATED}})
    return rows


def grade(value, direction, t_usable, t_poor):
    if value is None:
        return "good"
    s = 1.0 if direction == "max" else -1.0
    if t_poor is not None and s * value > s * t_poor:
        return "poor"
    if t_usable is not None and s * value > s * t_usable:
        return "usable"
    return "good"


def predict(row, th):
    grades = [row["base"]] + [grade(row["x"][k], CALIBRATED[k], *th[k]) for k in CALIBRATED]
    return min(grades, key=VERDICTS.index)


def score(rows, th, penalty):
    s = 0.0
    for r in rows:
        v, want = predict(r, th), RATING_VERDICT[r["rating"]]
        s += v == want
        s -= penalty * ((r["rating"] == "reject" and v == "good") + (r["rating"] == "keep" and v == "poor"))
    return s


# the checks that may grade poor: a view or a pose the body model cannot be rebuilt from (seen from the side or
# behind, crouching or sitting) means starting again. Texture and garment flaws are repaired (fix-up), and a small
# person or a face not found degrade a character that may still be kept (tfjs_pose, a keep, has both), so those
# vote usable only
POOR_CHECKS = ("facing_deg", "facing_unfaced_deg", "leg_extension")
LEVEL_CODE = {"poor": 0, "usable": 1, "good": 2}


def _options(rows, k, level):
    """[(threshold, grade code per row)] for check ``k`` at ``level`` (1 = usable, 0 = poor): off, then each
    midpoint between the rows' values."""
    vals = sorted({r["x"][k] for r in rows if r["x"][k] is not None})
    out = [(None, np.full(len(rows), 2, np.int8))]
    for t in (0.5 * (a + b) for a, b in zip(vals, vals[1:])):
        lim = (t, None) if level == 1 else (None, t)
        out.append((t, np.array([LEVEL_CODE[grade(r["x"][k], CALIBRATED[k], *lim)] for r in rows], np.int8)))
    return out


def fit(rows, penalty, max_checks=2):
    """Exhaustive: every set of up to ``max_checks`` checks voting usable, each at every candidate threshold,
    with at most one of ``POOR_CHECKS`` voting poor, scored on ``rows``. Of equally good choices the one with
    fewest checks is taken, then the middle one (the widest margin). A greedy order fits the first check to the
    noise before a better pair is tried; with a few dozen ratings an exhaustive search over pairs is cheap."""
    want = np.array([LEVEL_CODE[RATING_VERDICT[r["rating"]]] for r in rows], np.int8)
    base = np.array([LEVEL_CODE[r["base"]] for r in rows], np.int8)
    reject = np.array([r["rating"] == "reject" for r in rows])
    keep = np.array([r["rating"] == "keep" for r in rows])
    usable = {k: _options(rows, k, 1)[1:] for k in CALIBRATED}
    sets, grades = [], []
    for m in range(max_checks + 1):
        for combo in itertools.combinations(CALIBRATED, m):
            for picks in itertools.product(*(usable[k] for k in combo)):
                g = np.full(len(rows), 2, np.int8)
                for _, gg in picks:
                    g = np.minimum(g, gg)
                sets.append(tuple((k, t) for k, (t, _) in zip(combo, picks)))
                grades.append(g)
    U = np.minimum(np.array(grades), base)
    poor = [(None, None, np.full(len(rows), 2, np.int8))] + [
        (k, t, g) for k in POOR_CHECKS if k in CALIBRATED for t, g in _options(rows, k, 0)[1:]]
    best, pick = None, []
    for j, (_, _, g) in enumerate(poor):
        P = np.minimum(U, g)
        sc = (P == want).sum(axis=1) - penalty * (((P == 2) & reject) | ((P == 0) & keep)).sum(axis=1)
        top = sc.max()
        if best is None or top > best:
            best, pick = top, []
        if top == best:
            pick += [(len(sets[i]) + (j > 0), i, j) for i in np.flatnonzero(sc == top)]
    fewest = min(p[0] for p in pick)
    pick = [p for p in pick if p[0] == fewest]
    _, i, j = pick[len(pick) // 2]
    th = {k: [None, None] for k in CALIBRATED}
    for k, t in sets[i]:
        th[k][0] = t
    if poor[j][0] is not None:
        th[poor[j][0]][1] = poor[j][1]
    return th


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--ratings", default=os.path.join(ROOT, "..", "shared", "photos", "RATINGS.md"))
    ap.add_argument("--override")
    ap.add_argument("--folds", default="loo")
    ap.add_argument("--penalty", type=float, default=3.0)
    ap.add_argument("--checks", nargs="+", choices=sorted(CALIBRATED),
                    help="calibrate only these checks (the others keep no vote); default: all of CALIBRATED")
    args = ap.parse_args(argv)
    if args.checks:  # fewer candidates, less room to fit the noise of a few dozen ratings
        for k in set(CALIBRATED) - set(args.checks):
            del CALIBRATED[k]
    ratings = read_ratings(args.ratings)
    if args.override:
        ratings.update(read_ratings(args.override))
    rows = load(args.out, ratings)
    n = len(rows)
    k = n if args.folds == "loo" else int(args.folds)
    held = {}
    for f in range(k):
        test = [r for i, r in enumerate(rows) if i % k == f]
        th = fit([r for i, r in enumerate(rows) if i % k != f], args.penalty)
        for r in test:
            held[r["stem"]] = predict(r, th)
    agree = sum(held[r["stem"]] == RATING_VERDICT[r["rating"]] for r in rows)
    print(f"held-out ({'leave-one-out' if k == n else f'{k}-fold'}): {agree} of {n} agree ({100.0 * agree / n:.0f}%)")
    print("confusion (rows: rating, columns: held-out verdict)\n           good usable poor")
    for rating in ("keep", "fix-up", "reject"):
        c = [sum(1 for r in rows if r["rating"] == rating and held[r["stem"]] == v) for v in ("good", "usable", "poor")]
        print(f"  {rating:7s} {c[0]:5d} {c[1]:6d} {c[2]:4d}")
    for r in rows:
        print(f"  {r['stem'][:44]:44s} {r['rating']:7s} held-out {held[r['stem']]:6s}"
              + ("" if held[r["stem"]] == RATING_VERDICT[r["rating"]] else "  <- differs"))
    th = fit(rows, args.penalty)
    print("thresholds on all photos (for inference/checks/tuning.py LIMITS: (direction, good, usable)):")
    for key, (u, p) in th.items():
        if u is not None or p is not None:
            print(f'    "{key}": ("{CALIBRATED[key]}", {u!r}, {p!r}),')
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Benchmark cancelling: the worst time from the cancel flag being set to the job stopping, per stage (bound 0.5 s).

    .venv/bin/python tools/bench_cancel.py [--photo PHOTO] [--path builtin|learned] [--cancels 1] [--faces N]

The whole job (``pipeline.run``, bpy-free) runs on a worker thread as the Add operator runs it. First once to
the end, recording every time the job polls its cancel flag: the longest gap between two polls inside a stage
is the worst a cancel there can wait (a single native call: an unwrap, a marching cubes, a decimation). Then,
for each stage, ``--cancels`` runs set the flag at evenly spread moments inside that stage (from the first run's
timings) and measure how long the job takes to stop.
``--path learned`` uses the stand-in models (tests/fixtures/learned_job.py; needs ``onnx``).
"""

import argparse
import os
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))
sys.path.insert(0, os.path.join(ROOT, "tools"))
BOUND_S = 0.5


class Recorder:
    """The job's cancel callable: records when it is polled and in which stage, and answers the flag."""

    def __init__(self, set_at=None):
        self.flag = threading.Event()
        self.polls = []          # (time, stage, step: the last progress label)
        self.stage = self.label = "Starting"
        self.set_at = set_at     # (stage, seconds into it): set the flag then
        self._stage_t0 = time.perf_counter()
        self.set_time = None     # when the flag was planned to be set (the user's ESC)

    def progress(self, fraction, label):
        self.label = label
        stage = label.split(":")[0]
        if stage != self.stage:
            self.stage, self._stage_t0 = stage, time.perf_counter()

    def __call__(self):
        now = time.perf_counter()
        self.polls.append((now, self.stage, self.label))
        if self.set_at and self.set_time is None and self.stage == self.set_at[0] \
                and now - self._stage_t0 >= self.set_at[1]:
            self.set_time = self._stage_t0 + self.set_at[1]
            self.flag.set()
        return self.flag.is_set()


def _timer_setter(rec):
    """Sets the flag at the planned moment even when the job does not poll then (that is what is measured). A
    native call that holds the GIL (xatlas did) keeps this thread from running as well: the stop is timed from
    the planned moment, as the user pressed ESC then, not from when this thread got to set the flag."""
    def run():
        while rec.set_time is None and not done.is_set():
            if rec.stage == rec.set_at[0] and time.perf_counter() - rec._stage_t0 >= rec.set_at[1]:
                rec.set_time = rec._stage_t0 + rec.set_at[1]
                rec.flag.set()
                return
            time.sleep(0.002)
    done = threading.Event()
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return done


def run_job(pipeline, photo, options, rec):
    """(seconds per stage, error) of one job on a worker thread, as the Add operator runs it."""
    out = {}

    def work():
        try:
            out["result"] = pipeline.run(photo, options, progress=rec.progress, cancel=rec)
        except BaseException as err:  # noqa: BLE001 — measured, not handled
            out["error"] = err
        out["end"] = time.perf_counter()

    th = threading.Thread(target=work)
    th.start()
    th.join()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo", help="default: the rendered test photo a_pose_average (built-in path)")
    ap.add_argument("--path", default="builtin", choices=("builtin", "learned"))
    ap.add_argument("--cancels", type=int, default=1, help="cancel runs per stage")
    ap.add_argument("--faces", type=int, default=20000)
    ap.add_argument("--texture", type=int, default=1024)
    args = ap.parse_args()
    import importlib

    import core_package

    core_package.install(ROOT)
    pipeline = importlib.import_module("character_from_photo.pipeline")
    errors = importlib.import_module("character_from_photo.errors")
    options = pipeline.Options(texture_size=args.texture, target_faces=args.faces, path=args.path)
    photo = args.photo
    if args.path == "learned":
        from learned_job import write_learned_job

        job = write_learned_job(tempfile.mkdtemp(prefix="charphoto-bench-"),
                                lambda n: importlib.import_module("character_from_photo." + n),
                                os.path.join(ROOT, "build", "test-fixtures"))
        photo, options.models_dir, options.smpl_file = job.photo, job.models_dir, job.smpl
    elif photo is None:
        from photo_fixture import render_photos

        photo = os.path.join(render_photos(), "a_pose_average", "photo.png")

    rec = Recorder()
    t0 = time.perf_counter()
    res = run_job(pipeline, photo, options, rec)
    if "error" in res:
        print(f"the job failed: {res['error']}")
        return 1
    stages = list(res["result"].report["seconds"].items())
    print(f"{os.path.basename(photo)}, {args.path} path: {time.perf_counter() - t0:.1f} s, "
          f"{len(rec.polls)} cancel polls")
    print(f"{'stage':<26} {'seconds':>8} {'longest gap':>12} {'worst cancel→stop':>18}")
    worst_all = 0.0
    for stage, seconds in stages:
        polls = [(t, label) for t, s, label in rec.polls if s == stage]
        gap, gap_in = max(((b[0] - a[0], a[1]) for a, b in zip(polls, polls[1:])), default=(0.0, ""))
        stops = []
        for k in range(args.cancels):
            at = seconds * (k + 0.5) / args.cancels
            r = Recorder(set_at=(stage, at))
            done = _timer_setter(r)
            out = run_job(pipeline, photo, options, r)
            done.set()
            if isinstance(out.get("error"), errors.CancelledError) and r.set_time is not None:
                stops.append(out["end"] - r.set_time)
            elif r.set_time is None:
                stops.append(None)  # the stage ended before the planned moment (a faster run): not measured
            else:
                stops.append(float("inf"))  # finished or failed despite the flag
        measured = [x for x in stops if x is not None]
        worst = max(measured) if measured else 0.0
        worst_all = max(worst_all, worst, gap)
        flag = "" if max(worst, gap) <= BOUND_S else "  over the bound"
        shown = f"{worst:17.3f}s" if measured else f"{'n/a':>18}"
        print(f"{stage:<26} {seconds:8.2f} {gap:11.3f}s {shown} ({len(measured)} cancel run(s)){flag}"
              f"  longest gap after '{gap_in}'")
    print(f"worst: {worst_all:.3f} s (bound {BOUND_S} s)")
    return 0 if worst_all <= BOUND_S else 1


if __name__ == "__main__":
    sys.exit(main())

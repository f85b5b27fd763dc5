"""ESC stops the whole job within 0.5 s whatever stage it is in: the job runs on a ``ThreadJob`` worker as the
Add operator runs it, the flag is set in the middle of a stage that runs for seconds between its own progress
reports, and the worker must be done with a ``CancelledError`` within the bound (tools/bench_cancel.py measures
every stage).

The stop is timed from the moment the cancel was due, not from when this thread got to set it: a native call
that holds the GIL (xatlas's unwrap was one of 2-4 s) keeps this thread from running too, as it keeps
Blender's UI from seeing ESC."""

import importlib
import time

import pytest

BOUND_S = 0.5


@pytest.fixture(scope="module")
def modules(addon):
    return {n: importlib.import_module(f"{addon.__name__}.{n}")
            for n in ("pipeline", "errors", "operators.job_runner")}


@pytest.mark.parametrize("stage, after", [("Reconstructing the body", 1.5), ("Rigging", 0.5),
                                          ("Texturing: Unwrapping UVs", 0.3)])
def test_cancel_mid_stage_stops_within_half_a_second(modules, rendered_photos, stage, after):
    pipeline, errors, jr = modules["pipeline"], modules["errors"], modules["operators.job_runner"]
    photo = next(p for p in rendered_photos if p["name"] == "a_pose_average")["photo"]
    entered = {}

    def progress(fraction, label):
        if label == stage or (":" not in stage and label.split(":")[0] == stage):
            entered.setdefault("t", time.perf_counter())

    options = pipeline.Options(texture_size=1024, target_faces=20000, path="builtin")
    job = jr.ThreadJob(lambda p, cancelled: pipeline.run(photo, options, progress=progress, cancel=cancelled)).start()
    while "t" not in entered:
        assert job.poll().running, f"the job ended before {stage}: {job.poll().error}"
        time.sleep(0.005)
    t_set = entered["t"] + after
    while time.perf_counter() < t_set:
        time.sleep(0.005)
    assert job.poll().running, f"{stage} was over before the cancel"
    job.cancel()
    while job.poll().running and time.perf_counter() - t_set < 30:
        time.sleep(0.002)
    stop = time.perf_counter() - t_set
    state = job.poll()
    assert isinstance(state.error, errors.CancelledError), state.error
    print(f"{stage}: stopped {stop * 1000:.0f} ms after the flag")
    assert stop < BOUND_S, f"{stage} went on for {stop:.2f} s after the cancel flag"

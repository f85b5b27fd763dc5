"""The job runner without a window: a fake timer drives ``JobMonitor`` the way the window manager's event timer
drives a modal operator, over real worker threads (and, for the preview video, real generator steps).

What must hold: the work runs on another thread; progress reaches the main thread in order; the result is
handed to ``finish`` exactly once, on the main thread; ESC stops the work at its next check and nothing is
finished; an exception in the worker is re-raised on the main thread with the worker's own traceback."""

import importlib
import threading
import time
import traceback

import pytest


@pytest.fixture(scope="module")
def jr(addon):
    return importlib.import_module(addon.__name__ + ".operators.job_runner")


@pytest.fixture(scope="module")
def errors(addon):
    return importlib.import_module(addon.__name__ + ".errors")


class RecordingView:
    """Stands in for the progress bar and the status text; records what the main thread showed."""

    def __init__(self):
        self.shown, self.closed, self.threads = [], 0, set()

    def show(self, fraction, text):
        self.threads.add(threading.get_ident())
        self.shown.append((fraction, text))

    def close(self):
        self.closed += 1


class FakeTimer:
    """The window manager's event timer, faked: a TIMER event every ``interval`` seconds (and, optionally, an
    ESC press at one tick) until the modal handler stops returning RUNNING_MODAL."""

    def __init__(self, monitor, interval=0.005, escape_at=None, max_ticks=4000):
        self.monitor, self.interval, self.escape_at, self.max_ticks = monitor, interval, escape_at, max_ticks
        self.ticks = 0

    def run(self):
        while self.ticks < self.max_ticks:
            self.ticks += 1
            if self.escape_at is not None and self.ticks == self.escape_at:
                ret = self.monitor.escape()
            else:
                ret = self.monitor.timer()
            if ret != {"RUNNING_MODAL"}:
                return ret
            time.sleep(self.interval)
        raise AssertionError("the job never finished")


def _stepping_work(n, record, delay=0.002):
    def work(progress, cancelled):
        record["thread"] = threading.get_ident()
        for i in range(n):
            if cancelled():  # as the pipeline does between and inside its stages
                record["stopped_at"] = i
                raise record["errors"].CancelledError("Cancelled by the user; nothing was added.")
            progress((i + 1) / n, f"step {i + 1}")
            time.sleep(delay)
        return {"value": 42}
    return work


def test_result_reaches_the_main_thread_once_with_progress_in_order(jr, errors):
    record = {"errors": errors}
    finished = []
    view = RecordingView()
    job = jr.ThreadJob(_stepping_work(60, record)).start()
    monitor = jr.JobMonitor(job, view, lambda r: finished.append((r, threading.get_ident())) or {"FINISHED"},
                            "Test job")
    ret = FakeTimer(monitor).run()
    main = threading.get_ident()
    assert ret == {"FINISHED"}
    assert finished == [({"value": 42}, main)]            # once, on the main thread
    assert record["thread"] != main                        # the work ran on the worker thread
    assert view.threads == {main} and view.closed == 1     # only the main thread touched the view
    fractions = [f for f, _ in view.shown]
    assert len(fractions) >= 3 and fractions == sorted(fractions) and 0 < fractions[-1] <= 1.0
    assert all(t.startswith("Test job: ") and "ESC to cancel" in t for _, t in view.shown)
    job.join(1)


def test_escape_cancels_at_the_next_check_and_finishes_nothing(jr, errors):
    record = {"errors": errors}
    finished = []
    view = RecordingView()
    job = jr.ThreadJob(_stepping_work(10_000, record, delay=0.001)).start()
    monitor = jr.JobMonitor(job, view, lambda r: finished.append(r) or {"FINISHED"}, "Test job")
    with pytest.raises(errors.CancelledError, match="nothing was added"):
        FakeTimer(monitor, escape_at=5).run()
    assert finished == [] and view.closed == 1
    assert any("cancelling" in t for _, t in view.shown)
    assert 0 < record["stopped_at"] < 10_000                # it really stopped early
    job.join(1)


def test_worker_exception_is_raised_on_the_main_thread_with_its_traceback(jr):
    def failing(progress, cancelled):
        progress(0.5, "halfway")
        return {}["missing key"]

    view = RecordingView()
    job = jr.ThreadJob(failing).start()
    monitor = jr.JobMonitor(job, view, lambda r: pytest.fail("finish must not run"), "Test job")
    with pytest.raises(KeyError) as info:
        FakeTimer(monitor).run()
    frames = [f.name for f in traceback.extract_tb(info.value.__traceback__)]
    assert "failing" in frames                              # the worker's own frame is in the traceback
    assert view.closed == 1


def test_synchronous_run_is_the_same_work(jr, errors):
    record = {"errors": errors}
    job = jr.ThreadJob(_stepping_work(5, record))
    assert job.run_sync() == {"value": 42} and record["thread"] == threading.get_ident()


def test_step_job_runs_on_the_main_thread_and_closes_its_generator(jr, errors):
    closed = []

    def steps():
        try:
            for i in range(20):
                yield (i + 1) / 20, f"frame {i + 1}"
            return "done"
        finally:
            closed.append(threading.get_ident())

    view = RecordingView()
    monitor = jr.JobMonitor(jr.StepJob(steps()), view, lambda r: {"FINISHED"} if r == "done" else None, "Video")
    assert FakeTimer(monitor, interval=0).run() == {"FINISHED"}
    assert closed == [threading.get_ident()]
    view2 = RecordingView()
    monitor = jr.JobMonitor(jr.StepJob(steps(), cancel_message="Video cancelled"), view2,
                            lambda r: pytest.fail("finish must not run"), "Video")
    with pytest.raises(errors.CancelledError, match="Video cancelled"):
        FakeTimer(monitor, interval=0, escape_at=3).run()
    assert len(closed) == 2 and view2.closed == 1           # the generator's clean-up ran on cancel


def test_add_operator_has_no_redo_panel_that_could_start_a_second_job(addon):
    """The redo panel exists only for REGISTER operators and re-runs execute (here: the whole job)."""
    import bpy

    add = bpy.types.CHARPHOTO_OT_add_character
    assert "REGISTER" not in add.bl_options and "UNDO" in add.bl_options
    base = importlib.import_module(addon.__name__ + ".operators.base")
    assert issubclass(add, base.JobOperator)


def test_a_second_job_is_refused_while_one_runs(jr, addon, rendered_photos, clean_scene):
    """One job at a time: while a job holds the slot, Add (and every other job) is refused with a message naming
    the running job, and the scene is left as it was; once the job is over the slot is free again."""
    import bpy

    gate = threading.Event()
    running = jr.ThreadJob(lambda progress, cancelled: gate.wait(10)).start()
    jr.claim(running, "Character from Photo")
    photo = next(p for p in rendered_photos if p["name"] == "a_pose_average")["photo"]
    before = len(bpy.data.objects)
    try:
        with pytest.raises(RuntimeError, match="Character from Photo is still running: one job runs at a time"):
            bpy.ops.charphoto.add_character(filepath=photo)
        assert len(bpy.data.objects) == before
        assert jr.running_job()[0] is running
    finally:
        gate.set()
        running.join(5)
    assert jr.running_job() == (None, "")  # a finished job gives the slot back


def test_each_tick_hands_the_result_to_that_ticks_finish(jr):
    """The result is built with the context of the timer event that sees the job done (``timer(finish)``), not
    with the one captured when the job started (the user may have switched workspace, or the file changed)."""
    job = jr.ThreadJob(lambda progress, cancelled: "built").start()
    job.join(5)
    started_with = []
    monitor = jr.JobMonitor(job, RecordingView(), lambda r: started_with.append(r) or {"FINISHED"}, "Test job")
    now = []
    assert monitor.timer(lambda r: now.append(r) or {"FINISHED"}) == {"FINISHED"}
    assert now == ["built"] and started_with == []

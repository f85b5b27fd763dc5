"""Long jobs for modal operators, with no bpy: a worker thread or main-thread steps, progress, cancel, and the
hand-off of the result to the main thread.

- ``ThreadJob(work)`` runs ``work(progress, cancelled)`` (bpy-free code only: the pipeline) on a worker thread.
  The worker only writes its progress and, at the end, its result or exception, under a lock; nothing else is
  shared.
- ``StepJob(steps)`` drives a generator that yields ``(fraction, stage)`` and returns its result, one step per
  ``poll`` on the main thread (for work that must touch bpy, such as rendering frames).
- ``JobMonitor`` is the modal operator's side: each timer tick polls the job and shows its progress through a
  *view* (the window manager's progress bar and status text in Blender, a recorder in the tests); once the job
  is done it closes the view and hands the result to ``finish`` on the calling (main) thread, or re-raises the
  job's exception there, with the worker's traceback, for the operator's error net.

Both jobs also run synchronously (``run_sync``), which is what headless Blender does.

One job at a time (``claim``/``release``): a second job started while one runs is refused with a message that
names the running one. A cancelled worker stops at its next cancel point (``pipeline._CancelPoints``: a fraction
of a second) and holds the slot until it has stopped.
"""

import threading
from dataclasses import dataclass

from ..errors import CancelledError, InputError

RUNNING_MODAL = {"RUNNING_MODAL"}


@dataclass(frozen=True)
class JobState:
    """A snapshot of a job, taken on the main thread by ``poll``."""
    running: bool
    fraction: float = 0.0
    stage: str = ""
    cancel_requested: bool = False
    value: object = None
    error: BaseException = None

    def result(self):
        """The job's result; re-raises the job's exception (with its own traceback) on the calling thread."""
        if self.running:
            raise RuntimeError("the job is still running")
        if self.error is not None:
            raise self.error
        return self.value


class ThreadJob:
    """``work(progress, cancelled)`` on a daemon worker thread; ``poll()`` from the main thread."""

    def __init__(self, work, name="charphoto-job"):
        self._work = work
        self._name = name
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._fraction, self._stage = 0.0, "Starting"
        self._done, self._value, self._error = False, None, None
        self._thread = None

    # -- worker side --------------------------------------------------------------------------------
    def progress(self, fraction, stage):
        with self._lock:
            self._fraction, self._stage = float(fraction), str(stage)

    def cancelled(self):
        return self._cancel.is_set()

    def _run(self):
        value = error = None
        try:
            value = self._work(self.progress, self.cancelled)
        except BaseException as err:  # noqa: BLE001 — handed to the main thread, which reports it
            error = err
        with self._lock:
            self._done, self._value, self._error = True, value, error

    # -- main-thread side ---------------------------------------------------------------------------
    def start(self):
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        return self

    def cancel(self):
        self._cancel.set()

    def active(self):
        """Still working (not started counts: it is about to); no side effects, unlike ``poll`` of a StepJob."""
        with self._lock:
            return not self._done

    def stopping(self):
        return self._cancel.is_set()

    def poll(self):
        with self._lock:
            return JobState(running=not self._done, fraction=self._fraction, stage=self._stage,
                            cancel_requested=self._cancel.is_set(), value=self._value, error=self._error)

    def join(self, timeout=None):
        if self._thread is not None:
            self._thread.join(timeout)

    def run_sync(self):
        """Run the work on the calling thread (headless); returns its result or raises its exception."""
        try:
            return self._work(lambda fraction, stage: None, self.cancelled)
        finally:
            with self._lock:
                self._done = True


_slot_lock = threading.Lock()
_active = {"job": None, "title": ""}


def running_job():
    """(job, title) of the job that holds the slot and is still running, or (None, '')."""
    with _slot_lock:
        job = _active["job"]
        if job is not None and not job.active():
            _active["job"], _active["title"] = None, ""
            job = None
        return job, _active["title"]


def claim(job, title):
    """Take the one job slot for ``job``; InputError naming the job that holds it."""
    with _slot_lock:
        other = _active["job"]
        if other is not None and other is not job and other.active():
            stopping = other.stopping()
            raise InputError(
                f"{_active['title']} is still {'stopping after its cancel' if stopping else 'running'}: one job "
                f"runs at a time. {'Try again in a moment' if stopping else 'Wait for it to finish or press ESC to cancel it'}, "
                "then start this again.")
        _active["job"], _active["title"] = job, title


def release(job, force=False):
    """Give the slot back (only ``job``'s own); a cancelled worker still running keeps it until it stops, unless
    ``force`` (a synchronous run, over once it returns)."""
    with _slot_lock:
        if _active["job"] is job and (force or not job.active()):
            _active["job"], _active["title"] = None, ""


class StepJob:
    """A generator of ``(fraction, stage)`` steps that returns its result, advanced one step per ``poll``.

    Cancelling closes the generator (its ``finally`` blocks clean up) and the next ``poll`` reports a
    ``CancelledError``.
    """

    def __init__(self, steps, cancel_message="Cancelled"):
        self._steps = steps
        self._cancel_message = cancel_message
        self._cancel = False
        self._state = JobState(running=True, stage="Starting")

    def start(self):
        return self

    def cancel(self):
        self._cancel = True

    def active(self):
        return self._state.running

    def stopping(self):
        return self._cancel

    def poll(self):
        if not self._state.running:
            return self._state
        if self._cancel:
            self._steps.close()
            self._state = JobState(running=False, cancel_requested=True,
                                   error=CancelledError(self._cancel_message))
            return self._state
        try:
            fraction, stage = next(self._steps)
            self._state = JobState(running=True, fraction=float(fraction), stage=str(stage))
        except StopIteration as done:
            self._state = JobState(running=False, fraction=1.0, value=done.value)
        except Exception as err:  # noqa: BLE001 — re-raised on the main thread by result()
            self._steps.close()
            self._state = JobState(running=False, error=err)
        return self._state

    def run_sync(self):
        try:
            while True:
                next(self._steps)
        except StopIteration as done:
            return done.value
        finally:
            self._steps.close()


class JobMonitor:
    """What a modal operator does with a job on each event, with no bpy.

    ``view`` has ``show(fraction, text)`` and ``close()``; ``finish(result)`` builds the result into Blender
    and returns the operator's return set. ``timer()`` and ``escape()`` return the modal handler's set.
    """

    def __init__(self, job, view, finish, title):
        self.job = job
        self._view = view
        self._finish = finish
        self._title = title
        self._closed = False

    def escape(self):
        self.job.cancel()
        self._view.show(self.job.poll().fraction, f"{self._title}: cancelling…")
        return RUNNING_MODAL

    def timer(self, finish=None):
        """A timer tick. ``finish``: the operator's hand-off for this tick's context (default: the one given
        when the monitor was made)."""
        state = self.job.poll()
        if state.running:
            if not state.cancel_requested:
                self._view.show(state.fraction, f"{self._title}: {state.stage} ({state.fraction * 100:.0f}%)"
                                                " — ESC to cancel")
            return RUNNING_MODAL
        self.close()
        return (finish or self._finish)(state.result())  # raises the job's exception here, on the main thread

    @property
    def closed(self):
        return self._closed

    def close(self):
        """Close the view once (also called by the operator's error net and its ``cancel``)."""
        if not self._closed:
            self._closed = True
            self._view.close()

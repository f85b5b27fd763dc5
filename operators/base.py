"""What every operator shares: the error net, the character poll, and the modal-job plumbing.

Error net (after MPFB2's operator base class): ``execute`` (and ``modal``) wrap the subclass's hardened body,
``run(context)``. A ``CharPhotoError`` becomes ``self.report({'ERROR'}, message)``, a cancel an INFO line,
an ``OSError`` (a file the user named cannot be read or written) its reason; anything else is a bug: its
traceback goes to a log file under the extension's user folder and the one-line message names that file.
Every path returns ``{'CANCELLED'}`` and runs ``on_failure`` first, so a modal operator never leaves its timer
or progress bar behind.

Modal jobs: ``start_job`` runs a ``ThreadJob``/``StepJob`` (``job_runner.py``) synchronously when Blender has
no window (``bpy.app.background``), else under a window-manager timer with a progress bar, status text and ESC
to cancel; ``finish_job(context, result)`` then builds the result on the main thread.
"""

import bpy
from bpy.types import Operator

from ..addon_package import PACKAGE
from ..error_log import internal_error_message, write_error_log
from ..errors import CancelledError, CharPhotoError
from ..scene.selection import CHARACTER_PROP, character_objects, find_character  # noqa: F401  (the operators' API)
from .job_runner import JobMonitor, claim, release

def os_error_message(err):
    """One line for an ``OSError``: the file and the system's reason."""
    name = err.filename if getattr(err, "filename", None) else ""
    reason = err.strerror or str(err) or type(err).__name__
    return f"{name}: {reason}" if name else reason


class CharPhotoOperator(Operator):
    """Base class: subclasses implement ``run(context)``; ``execute`` calls it inside the error net."""

    def run(self, context):
        raise NotImplementedError

    def on_failure(self, context):
        """Undo what a failed run left behind (a modal timer, a progress bar); the default does nothing."""

    def execute(self, context):
        return self.guarded(context, self.run)

    def guarded(self, context, body, *args):
        try:
            return body(context, *args)
        except CancelledError as err:
            self._fail(context, {"INFO"}, str(err))
        except CharPhotoError as err:
            self._fail(context, {"ERROR"}, str(err))
        except OSError as err:
            self._fail(context, {"ERROR"}, os_error_message(err))
        except Exception as err:  # noqa: BLE001 — the net: a bug of ours, logged with its traceback
            log = write_error_log(PACKAGE, err, what=self._call_text())
            self._fail(context, {"ERROR"}, internal_error_message(err, log))
        return {"CANCELLED"}

    def _call_text(self):
        """``bpy.ops.<idname>(prop=value, …)`` for the log (the properties the user set)."""
        try:
            props = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.properties.keys()
                              if self.properties.is_property_set(k))
        except Exception:  # noqa: BLE001 — the log header must not fail
            props = ""
        return f"bpy.ops.{type(self).bl_idname}({props})"

    def _fail(self, context, kind, message):
        try:
            self.on_failure(context)
        finally:
            self.report(kind, message)


class CharacterOperator(CharPhotoOperator):
    """An operator on a selected character: poll needs one (and says so in the tooltip)."""

    need_mesh = False

    @classmethod
    def poll(cls, context):
        arm, mesh = find_character(context)
        if arm is None or (cls.need_mesh and mesh is None):
            cls.poll_message_set("Select a character made by Character from Photo")
            return False
        return True


class _WindowProgress:
    """The view of a modal job in Blender's window: the progress cursor, the status bar text, the timer.

    The status text goes to the workspace of the event being handled (``follow``): the user may switch
    workspaces while the job runs, and the one the job started in may be gone by then."""

    def __init__(self, context, timer):
        self._wm = context.window_manager
        self._workspace = None
        self._timer = timer
        self._wm.progress_begin(0, 100)
        self.follow(context)

    def follow(self, context):
        workspace = getattr(context, "workspace", None)
        if workspace != self._workspace:
            self._clear_text()
            self._workspace = workspace

    def _clear_text(self):
        try:
            if self._workspace is not None:
                self._workspace.status_text_set(None)
        except ReferenceError:  # the workspace was deleted meanwhile
            pass

    def show(self, fraction, text):
        self._wm.progress_update(int(max(0.0, min(1.0, fraction)) * 100))
        try:
            if self._workspace is not None:
                self._workspace.status_text_set(text)
        except ReferenceError:
            self._workspace = None

    def close(self):
        self._wm.event_timer_remove(self._timer)
        self._wm.progress_end()
        self._clear_text()


class JobOperator(CharPhotoOperator):
    """A modal operator around one long job; subclasses implement ``run`` (which calls ``start_job``) and
    ``finish_job(context, result)``."""

    job_title = "Character from Photo"
    timer_interval = 0.1
    block_input = False  # True: other events are swallowed while the job runs (main-thread steps edit the scene)
    _monitor = None
    _view = None

    def finish_job(self, context, result):
        raise NotImplementedError

    def start_job(self, context, job):
        """Run ``job``: one at a time (a second one is refused with a message naming the first)."""
        claim(job, self.job_title)
        if bpy.app.background or context.window is None:
            try:
                result = job.run_sync()
            finally:
                release(job, force=True)
            return self.finish_job(context, result)
        try:
            job.start()
            wm = context.window_manager
            self._view = _WindowProgress(context, wm.event_timer_add(self.timer_interval, window=context.window))
        except BaseException:
            job.cancel()
            release(job)
            raise
        self._monitor = JobMonitor(job, self._view, lambda result: self.finish_job(context, result), self.job_title)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        try:
            return self.guarded(context, self._modal_step, event)
        finally:
            if self._monitor is not None and self._monitor.closed:
                release(self._monitor.job)

    def _modal_step(self, context, event):
        self._view.follow(context)
        if event.type == "ESC" and event.value == "PRESS":
            return self._monitor.escape()
        if event.type != "TIMER":
            return {"RUNNING_MODAL"} if self.block_input else {"PASS_THROUGH"}
        # the result is built with the context of this event, not the one the job started in
        return self._monitor.timer(lambda result: self.finish_job(context, result))

    def on_failure(self, context):
        if self._monitor is not None:
            self._monitor.job.cancel()
            self._monitor.close()
            release(self._monitor.job)

    def cancel(self, context):  # Blender ends the modal operator (file closed, window gone)
        self.on_failure(context)

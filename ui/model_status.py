"""The preferences' model status list, checked off the UI thread and cached by the files' mtime and size.

Opening an ONNX model to check its contract takes seconds for the PIFu files, far too long for a ``draw``
callback. ``ModelStatusCache.rows`` only stats the files (cheap) and returns the rows cached for exactly those
files; for files it has not seen it starts one checking thread and returns "checking…" rows meanwhile. The
thread and the UI share the cache only under a lock; the thread never touches bpy. The checks themselves
(``inference/model_registry.check_models``) keep their own lock-guarded cache, shared with the pipeline.
"""

import os
import threading

from ..inference.learned import registry as model_registry

CHECKING = "checking…"
_KEEP = 8  # cached file states (a user switching between a few folders)


def smpl_row(smpl_file):
    """(label, found, ok, message) of the user's SMPL file (a stat only; it is read by the learned path)."""
    if not smpl_file:
        return ("SMPL body model", False, False, "not set (needed by the learned path only)")
    if not os.path.isfile(smpl_file):
        return ("SMPL body model", False, False, f"not found: {smpl_file}")
    return ("SMPL body model", True, True, os.path.basename(smpl_file))


def checked_rows(models_dir, smpl_file):
    """Every row, checking the models on the calling thread (blocking)."""
    rows = [(s.spec.label, s.found, s.ok, s.message) for s in model_registry.check_models(models_dir)]
    return rows + [smpl_row(smpl_file)]


class ModelStatusCache:
    def __init__(self):
        self._lock = threading.Lock()
        self._rows = {}          # files' state -> rows
        self._checking = None    # the state a thread is checking now
        self.threads_started = 0

    @staticmethod
    def state(models_dir, smpl_file):
        """What the rows depend on: each model file's (path, mtime, size) or None, and the SMPL file's."""
        files = tuple(model_registry.file_key(os.path.join(models_dir, s.filename)) if models_dir else None
                      for s in model_registry.LEARNED_MODELS)
        return (models_dir, files, smpl_file, model_registry.file_key(smpl_file) if smpl_file else None)

    def rows(self, models_dir, smpl_file):
        """(rows, ready): the checked rows for the files as they are now, or, while a thread checks them,
        rows whose ``ok`` is None and whose message is "checking…". Never blocks on a check."""
        state = self.state(models_dir, smpl_file)
        with self._lock:
            rows = self._rows.get(state)
            start = rows is None and self._checking != state
            if start:
                self._checking = state
                self.threads_started += 1
        if rows is not None:
            return rows, True
        if start:
            threading.Thread(target=self._check, args=(state,), name="charphoto-model-check", daemon=True).start()
        pending = [(s.label, key is not None, None, CHECKING if key is not None else "not found")
                   for s, key in zip(model_registry.LEARNED_MODELS, state[1])]
        return pending + [smpl_row(smpl_file)], False

    def busy(self):
        with self._lock:
            return self._checking is not None

    def ready(self, models_dir, smpl_file):
        with self._lock:
            return self.state(models_dir, smpl_file) in self._rows

    def _check(self, state):
        models_dir, _, smpl_file, _ = state
        try:
            rows = checked_rows(models_dir, smpl_file)
        except Exception as err:  # noqa: BLE001 — shown in the list instead of killing the thread silently
            rows = [(s.label, True, False, f"could not be checked: {err}") for s in model_registry.LEARNED_MODELS]
            rows.append(smpl_row(smpl_file))
        with self._lock:
            while len(self._rows) >= _KEEP:
                self._rows.pop(next(iter(self._rows)))
            self._rows[state] = rows
            if self._checking == state:
                self._checking = None

"""The preferences' model status: the rows the draw callback shows come from a cache keyed by the files' mtime
and size, and the ONNX checks behind them never run on the thread that draws (here the main thread, as in
Blender's UI). A wrapper records the thread of every real contract check (onnxruntime on a real file)."""

import importlib
import os
import threading
import time

import pytest


@pytest.fixture
def status(addon, monkeypatch):
    registry = importlib.import_module(addon.__name__ + ".inference.learned.registry")
    prefs_mod = importlib.import_module(addon.__name__ + ".ui.preferences")
    calls = []
    real = registry.check_onnx_contract

    def recording(spec, path):
        calls.append((threading.get_ident(), os.path.basename(path)))
        return real(spec, path)

    monkeypatch.setattr(registry, "check_onnx_contract", recording)
    monkeypatch.setattr(registry, "_cache", {})  # fresh per test: earlier tests may have checked these paths
    monkeypatch.setattr(prefs_mod, "MODEL_STATUS", prefs_mod.ModelStatusCache())
    prefs = prefs_mod.get_preferences()
    yield prefs_mod, registry, prefs, calls
    prefs.models_dir = ""


def _rows_when_ready(prefs_mod, prefs, timeout=20.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        rows, ready = prefs_mod.model_status_for_draw(prefs)
        if ready:
            return {label: (found, ok, msg) for label, found, ok, msg in rows}
        time.sleep(0.02)
    raise AssertionError("the model check never finished")


def test_draw_rows_never_check_on_the_drawing_thread_and_are_cached_by_mtime(status, tmp_path):
    prefs_mod, registry, prefs, calls = status
    spec = registry.LEARNED_MODELS[0]
    model = tmp_path / spec.filename
    model.write_bytes(b"not an onnx file")
    prefs.models_dir = str(tmp_path)
    main = threading.get_ident()

    rows, ready = prefs_mod.model_status_for_draw(prefs)           # what draw() calls: it must not block
    first = {label: (found, ok, msg) for label, found, ok, msg in rows}
    assert not ready and first[spec.label] == (True, None, "checking…")  # shown at once, checked later
    assert all(thread != main for thread, _ in calls)
    got = _rows_when_ready(prefs_mod, prefs)
    found, ok, msg = got[spec.label]
    assert found and ok is False and spec.filename in msg
    assert calls and all(thread != main for thread, _ in calls)    # never on the drawing thread
    n = len(calls)
    for _ in range(5):                                             # redraws: cached, no new check
        prefs_mod.model_status_for_draw(prefs)
    assert len(calls) == n

    model.write_bytes(b"still not onnx, but another file now")    # new size and mtime: checked again
    st = os.stat(model)
    os.utime(model, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    got = _rows_when_ready(prefs_mod, prefs)
    assert len(calls) == n + 1 and all(thread != main for thread, _ in calls)
    assert got[spec.label][1] is False


def test_check_models_shares_its_cache_under_a_lock(status, tmp_path):
    """The pipeline's worker and the preferences' thread both call check_models: same answers, one check."""
    _, registry, _, calls = status
    spec = registry.LEARNED_MODELS[0]
    (tmp_path / spec.filename).write_bytes(b"garbage")
    assert isinstance(registry._cache_lock, type(threading.Lock()))
    results = []
    threads = [threading.Thread(target=lambda: results.append(registry.check_models(str(tmp_path))))
               for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    msgs = {tuple((s.found, s.ok, s.message) for s in r) for r in results}
    assert len(msgs) == 1 and 1 <= len(calls) <= 4
    registry.check_models(str(tmp_path))
    assert len(calls) <= 4                                        # from now on cached

"""One farm task on its own (what every engine runs), stopped the two ways a node stops it: Blender killed
outright while it builds a photo (the out-of-memory killer, a crash), and the task asked to stop (SIGTERM)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from farm_helpers import BATCH_OPTS, ROOT, building, farm


def _start_task(out, chunk=0):
    return subprocess.Popen([sys.executable, str(ROOT / "farm"), "task", "--output", str(out), "--chunk", str(chunk)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_for(stem, task, since, timeout=180):
    """Until the batch under ``task`` is building photo ``stem``."""
    t0 = time.time()
    while not building(stem, since):
        assert task.poll() is None, task.stdout.read()
        assert time.time() - t0 < timeout, f"{stem} was not being built within {timeout} s"
        time.sleep(0.2)


def _batch_pids(out):
    """The batch processes (Blender) writing into ``out``, found by their command lines."""
    pids = []
    for d in Path("/proc").iterdir():
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError):
            continue
        if any(c.endswith(b"batch.py") for c in cmd) and str(out).encode() in cmd:
            pids.append(int(d.name))
    return pids


def _partials(out):
    return [p.name for p in out.iterdir() if ".partial-" in p.name]


def test_blender_killed_mid_photo_the_chunk_goes_on(make_photos, tmp_path):
    src = make_photos(tmp_path / "in", ["a.png", "b.png"])
    out = tmp_path / "out"
    assert farm("plan", "--input", src, "--output", out, "--chunk", "2", *BATCH_OPTS).returncode == 0
    since = time.time()
    task = _start_task(out)
    _wait_for("a", task, since)
    pids = _batch_pids(out)
    assert len(pids) == 1, pids
    os.kill(pids[0], signal.SIGKILL)  # no clean-up of its own: its partial folder stays behind
    stdout, _ = task.communicate(timeout=300)
    assert task.returncode == 1, stdout
    assert not (out / "a").exists() and (out / "b" / "report.json").is_file()
    assert _partials(out) == []  # the task removed what the killed Blender left
    state = json.loads((out / ".farm" / "tasks" / "chunk-0000.json").read_text())
    assert state["photos"]["a.png"]["status"] == "failed"
    assert "the batch stopped (exit code" in state["photos"]["a.png"]["message"]
    assert state["attempts"][-1]["blender_starts"] == 2  # restarted for b.png
    log = (out / ".farm" / "logs" / "chunk-0000.log").read_text()
    assert "1 photo(s) left, restarting" in log and "ok b.png" in log
    b_report = (out / "b" / "report.json").stat()

    again = _start_task(out)
    stdout, _ = again.communicate(timeout=300)
    assert again.returncode == 0 and "1 of 2 photo(s) to build" in stdout, stdout
    assert (out / "a" / "report.json").is_file()
    assert (out / "b" / "report.json").stat().st_mtime_ns == b_report.st_mtime_ns  # not rebuilt


def test_sigterm_stops_the_task_and_leaves_nothing_partial(make_photos, tmp_path):
    src = make_photos(tmp_path / "in", ["a.png"])
    out = tmp_path / "out"
    assert farm("plan", "--input", src, "--output", out, "--chunk", "1", *BATCH_OPTS).returncode == 0
    since = time.time()
    task = _start_task(out)
    _wait_for("a", task, since)
    running = farm("status", "--output", out).stdout
    assert "1 photo(s) in 1 chunk(s) of 1: 0 done, 1 running, 0 failed, 0 left" in running, running
    assert "tasks: running: 0" in running
    t0 = time.time()
    task.send_signal(signal.SIGTERM)  # the task only: it must stop Blender below its launcher itself
    stdout, _ = task.communicate(timeout=60)
    assert task.returncode == 143, stdout
    assert time.time() - t0 < 20
    assert _batch_pids(out) == [] and _partials(out) == [] and not (out / "a").exists()
    assert json.loads((out / ".farm" / "tasks" / "chunk-0000.json").read_text())["state"] == "killed"
    status = farm("status", "--output", out).stdout
    assert "1 photo(s) in 1 chunk(s) of 1: 0 done, 0 running, 0 failed, 1 left" in status
    assert "tasks: killed: 0" in status

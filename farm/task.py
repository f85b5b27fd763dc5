"""One farm task: run the batch on one chunk of the manifest.

- Photos whose result is already complete are skipped; when none is left, Blender is not even started.
- The batch reads a staging folder ``.farm/inputs/chunk-NNNN/`` of links to the chunk's missing photos (and
  their ``*_mask.png``), so it runs unchanged: one Blender start for the whole chunk.
- A failed photo never stops the chunk: the batch goes on by itself, and if Blender itself dies the task
  restarts it on the photos not yet reported (the one it was building counts as failed).
- Killed (SIGTERM from ``scancel`` or a farm's cancel, or SIGINT), it stops the batch and removes the hidden
  partial folder of the photo in progress; killed harder (SIGKILL), the next run of the chunk removes it.
- The batch's output goes to ``.farm/logs/chunk-NNNN.log`` (appended, one header per attempt); the state
  (photos done and failed with their messages, attempts, a heartbeat) to ``.farm/tasks/chunk-NNNN.json``.
Exit code: 0 when every photo of the chunk has its result, 1 when some failed, 2 for bad input,
3 when another run of the same chunk holds it, 143 when killed.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time

from . import manifest as mf
from .blender import batch_command
from .errors import FarmError

HEARTBEAT_S = 15.0
KILL_AFTER_S = 10.0  # a batch still running this long after SIGTERM gets SIGKILL (Slurm's KillWait is 30 s)
POSIX = os.name == "posix"
try:  # POSIX; a Windows worker runs without the per-chunk lock
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None


def logs_dir(out):
    return os.path.join(mf.farm_dir(out), "logs")


def tasks_dir(out):
    return os.path.join(mf.farm_dir(out), "tasks")


def state_path(out, index):
    return os.path.join(tasks_dir(out), mf.chunk_name(index) + ".json")


def log_path(out, index):
    return os.path.join(logs_dir(out), mf.chunk_name(index) + ".log")


def read_state(out, index):
    try:
        with open(state_path(out, index), encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def partial_folders(out, names=None):
    """The batch's hidden work folders (``.<stem>.partial-*``, see batch.process_photo) in ``out``, for the
    given photos or for all."""
    try:
        entries = os.listdir(out)
    except OSError:
        return []
    prefixes = None if names is None else tuple(f".{mf.stem(n)}.partial-" for n in names)
    return [os.path.join(out, e) for e in entries if e.startswith(".") and ".partial-" in e
            and (prefixes is None or e.startswith(prefixes))]


def remove_partials(out, names):
    for p in partial_folders(out, names):
        shutil.rmtree(p, ignore_errors=True)


def _link(src, dst):
    try:
        os.symlink(src, dst)
    except OSError:  # a file system or an OS without symbolic links: a copy, under the output folder
        shutil.copy2(src, dst)


def stage_inputs(input_dir, names, staging):
    """The staging folder the batch reads: links to ``names`` in ``input_dir`` and to their masks."""
    shutil.rmtree(staging, ignore_errors=True)
    os.makedirs(staging)
    for name in names:
        src = os.path.join(input_dir, name)
        if not os.path.isfile(src):
            raise FarmError(f"{src}: listed in the manifest but missing (is --input the same folder on this node?)")
        _link(src, os.path.join(staging, name))
        mask = mf.stem(name) + "_mask.png"
        if os.path.isfile(os.path.join(input_dir, mask)):
            _link(os.path.join(input_dir, mask), os.path.join(staging, mask))


def parse_line(line, names):
    """('ok'|'failed', name, seconds or None, message) for a batch line about one of ``names``, else None.
    Matched against the known names: a photo name may hold spaces, colons and brackets."""
    for prefix, status in (("ok ", "ok"), ("FAILED ", "failed")):
        if not line.startswith(prefix):
            continue
        rest = line[len(prefix):]
        for name in sorted(names, key=len, reverse=True):
            if not rest.startswith(name):
                continue
            tail = rest[len(name):]
            seconds = None
            if tail.startswith(" (") and " s):" in tail:
                try:
                    seconds = float(tail[2:tail.index(" s):")])
                except ValueError:
                    pass
                tail = tail[tail.index(" s):") + 3:]
            if tail.startswith(":"):
                return status, name, seconds, tail[1:].strip()
    return None


class _State:
    """The task state file, rewritten atomically at each change and at each heartbeat."""

    def __init__(self, out, index, names):
        self.path = state_path(out, index)
        old = read_state(out, index) or {}
        self.data = {"chunk": index, "photos": old.get("photos", {}), "attempts": old.get("attempts", [])}
        self.data["photos"] = {n: v for n, v in self.data["photos"].items() if n in names}
        self.lock = threading.Lock()

    def photo(self, name, **info):
        with self.lock:  # the heartbeat thread may be serialising the dict right now
            self.data["photos"][name] = info
        self.save()

    def save(self, **fields):
        with self.lock:
            self.data.update(fields, heartbeat=time.time())
            mf.write_atomic(self.path, json.dumps(self.data, indent=1, ensure_ascii=False) + "\n")


class _Chunk:
    def __init__(self, out, index, blender, input_dir=None, threads=None):
        self.manifest = mf.load(out)
        self.out = self.manifest["output"]
        chunks = self.manifest["chunks"]
        if not 0 <= index < len(chunks):
            raise FarmError(f"--chunk {index}: the plan has chunks 0 to {len(chunks) - 1}")
        self.index, self.names = index, chunks[index]
        self.input_dir = os.path.abspath(input_dir or self.manifest["input"])
        self.command = batch_command(blender)
        self.batch_args = list(self.manifest["batch_args"])
        if threads and not any(a == "--threads" or a.startswith("--threads=") for a in self.batch_args):
            self.batch_args += ["--threads", str(threads)]
        self.stopping = False
        self.child = None

    def _log(self, log, text):
        log.write(text)
        log.flush()

    def _run_batch(self, todo, log, state, attempt):
        """One batch process over ``todo``; returns (exit code, names it reported, its last line)."""
        staging = os.path.join(mf.farm_dir(self.out), "inputs", mf.chunk_name(self.index))
        cmd = self.command + ["--input", staging, "--output", self.out] + self.batch_args
        self._log(log, f"$ {' '.join(cmd)}\n")
        reported, last = set(), ""
        try:
            stage_inputs(self.input_dir, todo, staging)
            try:
                # its own process group, so a stop reaches Blender under any launcher script (signal the group)
                self.child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                              stdin=subprocess.DEVNULL, text=True, encoding="utf-8",
                                              errors="replace", bufsize=1, start_new_session=POSIX)
            except OSError as err:
                raise FarmError(f"--blender {cmd[0]}: cannot start it ({err.strerror or err})") from None
            for line in self.child.stdout:
                self._log(log, line)
                line = line.rstrip("\n")
                if line.strip():
                    last = line.strip()
                parsed = parse_line(line, todo)
                if parsed:
                    status, name, seconds, message = parsed
                    reported.add(name)
                    state.photo(name, status=status, seconds=seconds, attempt=attempt,
                                message="" if status == "ok" else message)
            rc = self.child.wait()
        finally:
            if self.child is not None and self.child.poll() is None:
                self._signal(signal.SIGKILL if POSIX else signal.SIGTERM)
                self.child.wait()
            shutil.rmtree(staging, ignore_errors=True)
            try:
                os.rmdir(os.path.dirname(staging))  # the last task out removes .farm/inputs
            except OSError:
                pass
        return rc, reported, last

    def _signal(self, sig):
        """``sig`` to the batch's whole process group (the launcher and Blender)."""
        if self.child is None or self.child.poll() is not None:
            return
        try:
            if POSIX:
                os.killpg(self.child.pid, sig)
            else:  # pragma: no cover
                self.child.terminate()
        except OSError:
            pass

    def _on_term(self, signum, frame):
        """SIGTERM (scancel, a farm's cancel) or SIGINT: stop the batch, harder if it lingers; the partial
        folder of the photo in progress is removed once it has exited."""
        self.stopping = True
        self._signal(signal.SIGTERM)
        if POSIX:
            t = threading.Timer(KILL_AFTER_S, self._signal, (signal.SIGKILL,))
            t.daemon = True
            t.start()

    def run(self):
        os.makedirs(logs_dir(self.out), exist_ok=True)
        os.makedirs(tasks_dir(self.out), exist_ok=True)
        lock = open(os.path.join(tasks_dir(self.out), mf.chunk_name(self.index) + ".lock"), "w")
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    print(f"farm: chunk {self.index} is being run by another task: nothing to do here", flush=True)
                    return 3
            return self._run_locked()
        finally:
            lock.close()

    def _run_locked(self):
        # a killed earlier run may have left the hidden work folder of the photo it was building
        remove_partials(self.out, self.names)
        formats = self.manifest["formats"]
        todo = [n for n in self.names if not mf.result_complete(self.out, n, formats)]
        state = _State(self.out, self.index, self.names)
        for n in self.names:
            if n not in todo:
                state.data["photos"][n] = dict(state.data["photos"].get(n) or {}, status="ok", message="")
        attempt = len(state.data["attempts"]) + 1
        t0 = time.time()
        record = {"attempt": attempt, "host": socket.gethostname(), "pid": os.getpid(), "started": t0,
                  "finished": None, "wall_seconds": None, "todo": len(todo), "skipped": len(self.names) - len(todo),
                  "blender_starts": 0, "state": "running"}
        state.data["attempts"].append(record)
        state.save(state="running")
        print(f"farm: chunk {self.index}: {len(todo)} of {len(self.names)} photo(s) to build, log "
              f"{log_path(self.out, self.index)}", flush=True)
        beat = threading.Event()

        def heartbeat():
            while not beat.wait(HEARTBEAT_S):
                state.save()

        threading.Thread(target=heartbeat, daemon=True).start()
        old_handlers = [(sig, signal.signal(sig, self._on_term)) for sig in (signal.SIGTERM, signal.SIGINT)]
        result = "done"
        try:
            with open(log_path(self.out, self.index), "a", encoding="utf-8") as log:
                self._log(log, f"=== chunk {self.index}, attempt {attempt}, {record['host']} pid {record['pid']}, "
                               f"{time.strftime('%Y-%m-%d %H:%M:%S')}: {len(todo)} to build, "
                               f"{len(self.names) - len(todo)} already complete\n")
                left, silent = list(todo), 0
                while left and not self.stopping:
                    record["blender_starts"] += 1
                    rc, reported, last = self._run_batch(left, log, state, attempt)
                    left = [n for n in left if n not in reported]
                    if not left or self.stopping:
                        break
                    # the batch ended before reporting these: it died building the first one (it builds in
                    # this order). Twice in a row without a photo reported (or bad arguments): it cannot start
                    # here, and the rest fail with its last line instead of one restart each.
                    why = f"the batch stopped (exit code {rc}) while building it"
                    silent = 0 if reported else silent + 1
                    if silent >= 2 or rc == 2:
                        for n in left:
                            state.photo(n, status="failed", seconds=None, attempt=attempt,
                                        message=f"the batch stopped (exit code {rc}): {last}")
                        left = []
                    else:
                        state.photo(left[0], status="failed", seconds=None, attempt=attempt, message=why)
                        left = left[1:]
                    self._log(log, f"=== {why}; {len(left)} photo(s) left, restarting\n" if left else "")
                if self.stopping:
                    result = "killed"
                    self._log(log, "=== killed: stopped the batch\n")
        finally:
            beat.set()
            for sig, handler in old_handlers:
                signal.signal(sig, handler)
            remove_partials(self.out, self.names)
            missing = [n for n in self.names if not mf.result_complete(self.out, n, formats)]
            if result != "killed" and missing:
                result = "failed"
            record.update(finished=time.time(), wall_seconds=round(time.time() - t0, 3), state=result)
            state.save(state=result)
        done = len(self.names) - len(missing)
        print(f"farm: chunk {self.index}: {result}, {done} of {len(self.names)} photo(s) complete in "
              f"{time.time() - t0:.1f} s", flush=True)
        return {"done": 0, "failed": 1, "killed": 143}[result]


def run_task(out, index, blender, input_dir=None, threads=None):
    return _Chunk(out, index, blender, input_dir=input_dir, threads=threads).run()

"""What a farm batch has made, read from the output folder alone: ``farm status`` and ``farm collect``.

A photo is *done* when its result folder is complete (``manifest.result_complete``), *failed* when its last
attempt failed (the task state keeps the batch's message), *running* when its chunk's task is running (its
heartbeat is recent) and it is not yet reported, and *left* otherwise (never run, or its task was killed).
"""

import csv
import io
import json
import os
import statistics
import time

from . import manifest as mf
from .task import HEARTBEAT_S, log_path, partial_folders, read_state

STALE_S = 6 * HEARTBEAT_S  # a running task rewrites its state at least this often


def _report(out, name):
    try:
        with open(os.path.join(out, mf.stem(name), "report.json"), encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def photo_rows(m, now=None):
    """One dict per photo of the plan: photo, chunk, status, message, and the report's numbers when done."""
    now = time.time() if now is None else now
    out, rows = m["output"], []
    for index, names in enumerate(m["chunks"]):
        state = read_state(out, index) or {}
        running = state.get("state") == "running" and now - state.get("heartbeat", 0) < STALE_S
        attempt = len(state.get("attempts", []))
        for name in names:
            row = {"photo": name, "chunk": index, "result": mf.stem(name), "status": "left", "message": "",
                   "verdict": "", "total_seconds": "", "vertices": "", "faces": "", "bones": "", "warnings": ""}
            info = state.get("photos", {}).get(name) or {}
            if mf.result_complete(out, name, m["formats"]):
                report = _report(out, name) or {}
                row.update(status="done", verdict=(report.get("quality") or {}).get("verdict", ""),
                           total_seconds=report.get("total_seconds", ""), vertices=report.get("vertices", ""),
                           faces=report.get("faces", ""), bones=report.get("bones", ""),
                           warnings=len(report.get("warnings", [])), seconds=report.get("seconds", {}))
            elif running and info.get("attempt") != attempt:
                row["status"] = "running"
            elif info.get("status") == "failed":
                row.update(status="failed", message=info.get("message", ""))
            rows.append(row)
    return rows


def task_rows(m, now=None):
    now = time.time() if now is None else now
    out, rows = m["output"], []
    for index, names in enumerate(m["chunks"]):
        state = read_state(out, index) or {}
        st = state.get("state", "not started")
        if st == "running" and now - state.get("heartbeat", 0) >= STALE_S:
            st = "stopped (no heartbeat)"
        rows.append({"chunk": index, "photos": len(names), "state": st, "attempts": state.get("attempts", []),
                     "log": log_path(out, index)})
    return rows


def counts(rows):
    c = {"done": 0, "running": 0, "failed": 0, "left": 0}
    for r in rows:
        c[r["status"]] += 1
    return c


def status_text(m):
    rows, tasks = photo_rows(m), task_rows(m)
    c = counts(rows)
    lines = [f"{m['photos']} photo(s) in {len(m['chunks'])} chunk(s) of {m['chunk_size']}: {c['done']} done, "
             f"{c['running']} running, {c['failed']} failed, {c['left']} left"]
    states = {}
    for t in tasks:
        states.setdefault(t["state"], []).append(t["chunk"])
    lines.append("tasks: " + "; ".join(f"{k}: {_ranges(v)}" for k, v in sorted(states.items())))
    for r in rows:
        if r["status"] == "failed":
            lines.append(f"failed {r['photo']} (chunk {r['chunk']}): {r['message']}")
    partial = partial_folders(m["output"])
    if partial:
        lines.append(f"{len(partial)} hidden partial folder(s) of photos in progress or of killed tasks (the "
                     "next run of their chunk removes them): " + ", ".join(os.path.basename(p) for p in partial))
    lines.append(f"logs: {os.path.join(mf.farm_dir(m['output']), 'logs')}")
    return "\n".join(lines), c


def _ranges(values):
    from .slurm import array_spec
    return array_spec(values)


def _timings(rows, tasks):
    secs = [float(r["total_seconds"]) for r in rows if r["status"] == "done" and r["total_seconds"] != ""]
    stages = {}
    for r in rows:
        for k, v in (r.get("seconds") or {}).items():
            stages.setdefault(k, []).append(float(v))
    attempts = [a for t in tasks for a in t["attempts"] if a.get("wall_seconds") is not None]
    built = sum(a.get("todo", 0) for a in attempts)
    wall = sum(a["wall_seconds"] for a in attempts)
    t = {"photos_timed": len(secs),
         "photo_seconds_mean": round(statistics.mean(secs), 3) if secs else None,
         "photo_seconds_median": round(statistics.median(secs), 3) if secs else None,
         "photo_seconds_max": round(max(secs), 3) if secs else None,
         "stage_seconds_mean": {k: round(statistics.mean(v), 3) for k, v in stages.items()},
         "task_attempts": len(attempts), "blender_starts": sum(a.get("blender_starts", 0) for a in attempts),
         "task_wall_seconds_sum": round(wall, 3),
         # what a photo costs a node, Blender's start-up and the skipping included
         "task_wall_seconds_per_photo_built": round(wall / built, 3) if built else None}
    starts = [a["started"] for a in attempts]
    ends = [a["finished"] for a in attempts]
    t["first_start_to_last_end_seconds"] = round(max(ends) - min(starts), 3) if attempts else None
    return t


CSV_FIELDS = ["photo", "chunk", "result", "status", "verdict", "total_seconds", "vertices", "faces", "bones",
              "warnings", "message"]


def collect(m):
    """Write OUT/summary.csv and OUT/summary.json; returns the summary dict."""
    out = m["output"]
    rows, tasks = photo_rows(m), task_rows(m)
    verdicts = {}
    for r in rows:
        if r["status"] == "done":
            verdicts[r["verdict"] or "unknown"] = verdicts.get(r["verdict"] or "unknown", 0) + 1
    summary = {"input": m["input"], "output": out, "photos": m["photos"], "chunks": len(m["chunks"]),
               "chunk_size": m["chunk_size"], "batch_args": m["batch_args"], "counts": counts(rows),
               "verdicts": verdicts,
               "failures": [{"photo": r["photo"], "chunk": r["chunk"], "message": r["message"]}
                            for r in rows if r["status"] == "failed"],
               "left": [r["photo"] for r in rows if r["status"] in ("left", "running")],
               "timings": _timings(rows, tasks),
               "tasks": [{"chunk": t["chunk"], "photos": t["photos"], "state": t["state"],
                          "attempts": len(t["attempts"]),
                          "wall_seconds": sum(a.get("wall_seconds") or 0 for a in t["attempts"]),
                          "log": os.path.relpath(t["log"], out)} for t in tasks],
               "partial_folders": [os.path.basename(p) for p in partial_folders(out)],
               "results": [{k: r[k] for k in CSV_FIELDS} for r in rows]}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r[k] for k in CSV_FIELDS})
    mf.write_atomic(os.path.join(out, "summary.csv"), buf.getvalue())
    mf.write_atomic(os.path.join(out, "summary.json"), json.dumps(summary, indent=1, ensure_ascii=False) + "\n")
    return summary

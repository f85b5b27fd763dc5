"""Slurm: an sbatch job array over the chunks still incomplete, and a collect job chained after it.

The array script is written to ``.farm/slurm-array.sh`` and can be submitted by hand too; each array task
runs ``farm task --chunk $SLURM_ARRAY_TASK_ID``. The collect job (``.farm/slurm-collect.sh``) waits with
``--dependency=afterany`` so a summary is written whatever the tasks' exit codes.
"""

import json
import os
import re
import shlex
import subprocess
import sys
import time

from . import manifest as mf
from .errors import FarmError

FARM_ENTRY = os.path.dirname(os.path.abspath(__file__))  # `python3 <this folder>` runs the farm tool


def array_spec(indices, concurrency=0):
    """[0, 1, 2, 5, 7, 8] -> '0-2,5,7-8', plus '%N' for at most N tasks at once."""
    parts, start = [], None
    for i, v in enumerate(indices):
        if start is None:
            start = v
        if i + 1 == len(indices) or indices[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ",".join(parts) + (f"%{concurrency}" if concurrency else "")


def _directive(line):
    """An extra sbatch line as given ('--account=x', '#SBATCH --qos=y') -> '#SBATCH --account=x'."""
    line = line.strip()
    if line.startswith("#SBATCH"):
        line = line[len("#SBATCH"):].strip()
    if not line.startswith("-"):
        raise FarmError(f"--sbatch {line!r}: give an sbatch option, e.g. --sbatch=--account=myproject")
    return "#SBATCH " + line


def _header(name, opts, log):
    lines = ["#!/bin/bash", f"#SBATCH --job-name={name}", f"#SBATCH --output={log}"]
    for flag, value in (("partition", opts.partition), ("time", opts.time), ("cpus-per-task", opts.cpus_per_task),
                        ("mem", opts.mem)):
        if value:
            lines.append(f"#SBATCH --{flag}={value}")
    return lines


def _farm_command(opts, *args):
    return " ".join(shlex.quote(a) for a in [opts.python or sys.executable, FARM_ENTRY, *args])


def write_scripts(m, opts, indices):
    """Write the array and collect scripts; returns their paths."""
    out, fd = m["output"], mf.farm_dir(m["output"])
    if any(c.isspace() for c in out):  # #SBATCH --output=... cannot carry it
        raise FarmError(f"--output {out!r}: Slurm's #SBATCH lines cannot hold a path with spaces; choose another")
    logs = os.path.join(fd, "logs")
    os.makedirs(logs, exist_ok=True)
    array = _header(opts.job_name, opts, os.path.join(logs, "slurm-%A_%a.out"))
    array.append(f"#SBATCH --array={array_spec(indices, opts.concurrency)}")
    array += [_directive(x) for x in opts.sbatch]
    task_args = ["task", "--output", out, "--chunk", "${SLURM_ARRAY_TASK_ID}", "--blender", opts.blender]
    if opts.cpus_per_task:
        task_args += ["--threads", str(opts.cpus_per_task)]
    cmd = _farm_command(opts, *task_args).replace("'${SLURM_ARRAY_TASK_ID}'", '"${SLURM_ARRAY_TASK_ID}"')
    array += ["# one chunk of the manifest per array task: the batch on its photos still missing",
              f"exec {cmd}", ""]
    collect = ["#!/bin/bash", f"#SBATCH --job-name={opts.job_name}-collect",
               f"#SBATCH --output={os.path.join(logs, 'slurm-collect-%j.out')}"]
    if opts.partition:
        collect.append(f"#SBATCH --partition={opts.partition}")
    collect += ["#SBATCH --time=00:30:00", "#SBATCH --cpus-per-task=1"]
    collect += [_directive(x) for x in opts.sbatch]
    collect += [f"exec {_farm_command(opts, 'collect', '--output', out)}", ""]
    paths = os.path.join(fd, "slurm-array.sh"), os.path.join(fd, "slurm-collect.sh")
    for path, lines in zip(paths, (array, collect)):
        mf.write_atomic(path, "\n".join(lines))
        os.chmod(path, 0o755)
    return paths


def _check_array_size(top):
    """Array indices must stay below the cluster's MaxArraySize (1001 by default): say so before sbatch
    refuses with a vaguer message."""
    try:
        proc = subprocess.run(["scontrol", "show", "config"], capture_output=True, text=True, timeout=60)
        limit = int(re.search(r"^MaxArraySize\s*=\s*(\d+)", proc.stdout, re.M).group(1))
    except (OSError, subprocess.TimeoutExpired, AttributeError, ValueError):
        return
    if top >= limit:
        raise FarmError(f"chunk {top} is past this cluster's MaxArraySize ({limit}, indices 0 to {limit - 1}): "
                        "plan with a larger --chunk (and --replan)")


def _sbatch(args):
    wait = "--wait" in args  # then sbatch returns when the job has ended: no time limit of ours
    try:
        proc = subprocess.run(["sbatch", "--parsable", *args], capture_output=True, text=True,
                              timeout=None if wait else 120)
    except FileNotFoundError:
        raise FarmError("sbatch not found: run this on a Slurm submit host (or use --no-submit)") from None
    except subprocess.TimeoutExpired:
        raise FarmError("sbatch did not answer in 120 s") from None
    if proc.returncode != 0:
        msg = (proc.stderr.strip() or proc.stdout.strip()).splitlines()
        raise FarmError(f"sbatch failed: {msg[-1] if msg else f'exit code {proc.returncode}'}")
    return proc.stdout.strip().split(";")[0]  # 'JOBID' or 'JOBID;CLUSTER'


def submit(m, opts):
    """Submit the incomplete chunks (all with ``opts.all``) and the collect job; returns (array id, collect
    id), either None when nothing was submitted."""
    indices = list(range(len(m["chunks"]))) if opts.all else mf.incomplete_chunks(m)
    if not indices:
        from .collect import collect
        collect(m)  # what the collect job would have written
        print(f"farm: every photo in {m['output']} is complete: nothing to submit; wrote summary.json", flush=True)
        return None, None
    array_script, collect_script = write_scripts(m, opts, indices)
    if opts.no_submit:
        print(f"farm: wrote {array_script} ({len(indices)} task(s)) and {collect_script}", flush=True)
        return None, None
    _check_array_size(max(indices))
    array_id = _sbatch([array_script])
    print(f"farm: submitted job array {array_id} ({len(indices)} task(s): {array_spec(indices)})", flush=True)
    dep = f"--dependency=afterany:{array_id}"
    if opts.wait:  # sbatch --wait on the collect job: returns once the array and the summary are done
        _record(m["output"], array_id, None, indices)
        print("farm: waiting for it and for its collect job", flush=True)
        collect_id = _sbatch([dep, "--wait", collect_script])
    else:
        collect_id = _sbatch([dep, collect_script])
        _record(m["output"], array_id, collect_id, indices)
        print(f"farm: collect job {collect_id} runs after it; 'farm status --output {m['output']}' meanwhile",
              flush=True)
    return array_id, collect_id


def _record(out, array_id, collect_id, indices):
    """Append the submission to .farm/submissions.json (what was sent when: for the user, not for status)."""
    path = os.path.join(mf.farm_dir(out), "submissions.json")
    try:
        with open(path, encoding="utf-8") as f:
            subs = json.load(f)
    except (OSError, ValueError):
        subs = []
    subs.append({"engine": "slurm", "array_job": array_id, "collect_job": collect_id, "chunks": indices,
                 "time": time.strftime("%Y-%m-%dT%H:%M:%S")})
    mf.write_atomic(path, json.dumps(subs, indent=1) + "\n")


_TIME = re.compile(r"^(\d+-)?\d+(:\d+){0,2}$|^\d+-\d+$")


def check_time(value):
    """Slurm's time formats: minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS."""
    if value and not _TIME.match(value):
        raise FarmError(f"--time {value!r}: use minutes, HH:MM:SS or D-HH:MM:SS")
    return value

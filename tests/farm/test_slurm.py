"""A real one-node Slurm on localhost runs the farm batch: 6 photos in 3 array tasks and the chained collect job;
then a failing photo, an array task killed with scancel while it builds, and a re-submission that redoes
exactly the missing results and leaves nothing partial behind."""

import json
import re
import time

import pytest
from farm_helpers import BATCH_OPTS, building, farm

SLURM_OPTS = ["--chunk", "2", "--partition", "test", "--time", "15:00", "--cpus-per-task", "1", "--mem", "1G",
              "--concurrency", "2", "--sbatch=--comment=charphoto-test"]


def _results(out):
    """stem -> (inode, mtime_ns) of each result's report.json: a rebuilt result gets a new one."""
    found = {}
    for d in out.iterdir():
        r = d / "report.json"
        if d.is_dir() and not d.name.startswith(".") and r.is_file():
            st = r.stat()
            found[d.name] = (st.st_ino, st.st_mtime_ns)
    return found


def _leftovers(out):
    return sorted(p.name for p in out.iterdir() if ".partial-" in p.name) + \
        sorted(p.name for p in (out / ".farm").glob("inputs/*"))


def _job(cluster, job_id):
    """`scontrol show job` fields of one job (or of every task of an array) as one dict per job."""
    text = cluster.run("scontrol", "show", "job", "-o", str(job_id)).stdout
    return [dict(kv.split("=", 1) for kv in line.split() if "=" in kv) for line in text.splitlines() if line.strip()]


def _wait_idle(cluster, timeout=240):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if not cluster.run("squeue", "-h", "-o", "%i").stdout.strip():
            return
        time.sleep(1)
    raise AssertionError(f"jobs still queued after {timeout} s: {cluster.run('squeue').stdout}")


@pytest.fixture(scope="module")
def first_batch(slurm, make_photos, tmp_path_factory):
    src = make_photos(tmp_path_factory.mktemp("photos"), [f"p{i}.png" for i in range(1, 7)])
    out = tmp_path_factory.mktemp("farm") / "out"
    t0 = time.time()
    proc = farm("slurm", "--input", src, "--output", out, *SLURM_OPTS, "--wait", *BATCH_OPTS, env=slurm.env,
                timeout=400)
    wall = time.time() - t0
    print(f"slurm, 6 photos in 3 tasks: {wall:.0f} s")
    return src, out, proc, wall


def test_six_photos_in_three_tasks_and_the_summary(slurm, first_batch):
    src, out, proc, wall = first_batch
    assert proc.returncode == 0, proc.stdout + proc.stderr + slurm.logs()
    array_id = re.search(r"submitted job array (\d+) \(3 task\(s\): 0-2\)", proc.stdout).group(1)
    assert sorted(_results(out)) == [f"p{i}" for i in range(1, 7)]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"done": 6, "running": 0, "failed": 0, "left": 0}
    assert sum(summary["verdicts"].values()) == 6 and summary["failures"] == []
    assert summary["timings"]["photos_timed"] == 6 and summary["timings"]["photo_seconds_mean"] > 0
    assert summary["timings"]["blender_starts"] == 3  # one Blender per task, not per photo
    csv_rows = (out / "summary.csv").read_text().splitlines()
    assert csv_rows[0].startswith("photo,chunk,result,status,verdict") and len(csv_rows) == 7
    assert all(",done," in r for r in csv_rows[1:])
    assert sorted(p.name for p in (out / ".farm" / "logs").glob("chunk-*.log")) == \
        ["chunk-0000.log", "chunk-0001.log", "chunk-0002.log"]
    assert len(list((out / ".farm" / "logs").glob(f"slurm-{array_id}_*.out"))) == 3
    assert _leftovers(out) == []
    # what Slurm itself says it ran: the options reached it, the collect job waited for the whole array
    tasks = _job(slurm, array_id)
    assert len(tasks) == 3
    for t in tasks:
        assert t["JobState"] == "COMPLETED" and t["Partition"] == "test" and t["TimeLimit"] == "00:15:00"
        assert t["NumCPUs"] == "1" and t["MinMemoryNode"] == "1G" and t["Comment"] == "charphoto-test"
    collect = [j for j in _job(slurm, "") if j.get("JobName") == "charphoto-collect"]
    assert len(collect) == 1 and collect[0]["JobState"] == "COMPLETED"
    assert collect[0]["Dependency"] in ("(null)", f"afterany:{array_id}_*(unfulfilled)") or \
        f"afterany:{array_id}" in collect[0]["Dependency"]
    status = farm("status", "--output", out)
    assert "6 photo(s) in 3 chunk(s) of 2: 6 done, 0 running, 0 failed, 0 left" in status.stdout


def test_failed_photo_killed_task_and_resubmission(slurm, first_batch, make_photos):
    src, out, proc, _ = first_batch
    assert proc.returncode == 0, "the first batch failed"
    before = _results(out)
    (src / "q1_broken.png").write_bytes(b"\x89PNG\r\n\x1a\n this is no image")  # fails, then q2 still runs
    make_photos(src, ["q2.png", "q3.png"])  # q3 is killed while it builds
    submitted = time.time()
    sub = farm("slurm", "--input", src, "--output", out, *SLURM_OPTS, *BATCH_OPTS, env=slurm.env)
    assert sub.returncode == 0, sub.stdout + sub.stderr
    m = json.loads((out / ".farm" / "manifest.json").read_text())
    assert m["chunks"][3:] == [["q1_broken.png", "q2.png"], ["q3.png"]]
    array_id = re.search(r"submitted job array (\d+) \(2 task\(s\): 3-4\)", sub.stdout).group(1)  # only those
    t0 = time.time()
    while not building("q3", submitted):  # q3 is being built
        assert time.time() - t0 < 180, farm("status", "--output", out).stdout
        time.sleep(0.2)
    slurm.run("scancel", f"{array_id}_4")
    _wait_idle(slurm)
    after_kill = _results(out)
    assert "q3" not in after_kill and "q2" in after_kill and "q1_broken" not in after_kill
    assert {k: after_kill[k] for k in before} == before  # the first six untouched
    assert _leftovers(out) == [], _leftovers(out)  # the killed task removed its partial folder
    state = json.loads((out / ".farm" / "tasks" / "chunk-0004.json").read_text())
    assert state["state"] == "killed", state
    status = farm("status", "--output", out).stdout
    assert "9 photo(s) in 5 chunk(s) of 2: 7 done, 0 running, 1 failed, 1 left" in status, status
    assert "failed q1_broken.png (chunk 3): 'q1_broken.png' is not an image" in status
    summary = json.loads((out / "summary.json").read_text())  # the collect job ran after the killed array
    assert summary["counts"]["left"] == 1 and summary["left"] == ["q3.png"]

    # again: only the chunks with a missing result run, and of them only the missing photos are built
    again = farm("slurm", "--output", out, *SLURM_OPTS[2:], "--wait", env=slurm.env, timeout=300)
    assert again.returncode == 1, again.stdout + again.stderr  # q1_broken still fails
    assert re.search(r"submitted job array \d+ \(2 task\(s\): 3-4\)", again.stdout), again.stdout
    final = _results(out)
    assert sorted(final) == sorted([f"p{i}" for i in range(1, 7)] + ["q2", "q3"])
    assert {k: final[k] for k in after_kill} == after_kill  # nothing complete was rebuilt
    assert _leftovers(out) == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"done": 8, "running": 0, "failed": 1, "left": 0}
    assert [f["photo"] for f in summary["failures"]] == ["q1_broken.png"]
    assert "is not an image" in summary["failures"][0]["message"]
    log3 = (out / ".farm" / "logs" / "chunk-0003.log").read_text()
    assert "attempt 2" in log3 and "1 to build, 1 already complete" in log3
    assert "FAILED q1_broken.png" in log3 and "ok q2.png" in log3
    assert "attempt 2" not in (out / ".farm" / "logs" / "chunk-0000.log").read_text()  # never re-run


def test_an_array_past_the_clusters_limit_is_refused_before_sbatch(slurm, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for i in range(7):  # 7 chunks of 1: index 6, and the test cluster's MaxArraySize is 6
        (src / f"p{i}.png").write_bytes(b"never built")
    jobs = slurm.run("squeue", "-h", "-o", "%i").stdout
    proc = farm("slurm", "--input", src, "--output", tmp_path / "out", "--chunk", "1", env=slurm.env)
    assert proc.returncode == 2 and "past this cluster's MaxArraySize (6" in proc.stderr, proc.stdout + proc.stderr
    assert slurm.run("squeue", "-h", "-o", "%i").stdout == jobs  # nothing was submitted

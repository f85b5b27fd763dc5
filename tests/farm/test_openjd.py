"""The Open Job Description template passes `openjd check`, and `openjd run` (the session runtime farm workers use)
builds 4 photos in 2 tasks; run again, it builds nothing."""

import json
import subprocess
import time

from farm_helpers import BATCH_OPTS, farm


def test_openjd_check_and_run_four_photos_in_two_tasks(make_photos, openjd_cli, tmp_path):
    src = make_photos(tmp_path / "photos", ["a.png", "b.png", "c d.png", "e.png"])
    out = tmp_path / "out"
    proc = farm("openjd", "--input", src, "--output", out, "--chunk", "2", *BATCH_OPTS)
    assert proc.returncode == 0, proc.stderr
    template, params = out / ".farm" / "openjd-job.yaml", out / ".farm" / "openjd-params.json"
    check = subprocess.run([openjd_cli, "check", str(template)], capture_output=True, text=True, timeout=120)
    assert check.returncode == 0 and "passes validation checks" in check.stdout, check.stdout + check.stderr

    t0 = time.time()
    run = subprocess.run([openjd_cli, "run", str(template), "--job-param", f"file://{params}"], capture_output=True,
                         text=True, timeout=500)
    print(f"openjd run, 4 photos in 2 tasks: {time.time() - t0:.0f} s")
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "Chunk(INT) = 0" in run.stdout and "Chunk(INT) = 1" in run.stdout
    for stem in ("a", "b", "c d", "e"):
        report = json.loads((out / stem / "report.json").read_text())
        assert (out / stem / f"{report['files'][0]}").is_file() and any(f.endswith(".glb") for f in report["files"])
    assert farm("collect", "--output", out).returncode == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"done": 4, "running": 0, "failed": 0, "left": 0}
    assert [t["state"] for t in summary["tasks"]] == ["done", "done"]

    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("*/report.json")}
    rerun = subprocess.run([openjd_cli, "run", str(template), "--job-param", f"file://{params}"], capture_output=True,
                           text=True, timeout=120)
    assert rerun.returncode == 0 and rerun.stdout.count("0 of 2 photo(s) to build") == 2, rerun.stdout[-3000:]
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/report.json")} == mtimes

"""The farm tool without a farm: the plan is deterministic and resumable, lists photos as the batch does, keeps
paths absolute, refuses what would go wrong on the cluster with one line, and writes the job files the engines
read (the real engines run them in tests/farm)."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from farm import manifest as mf  # noqa: E402
from farm.blender import batch_command  # noqa: E402
from farm.slurm import array_spec  # noqa: E402
from farm.task import parse_line  # noqa: E402

OPTS = ["--format", "glb", "--texture", "1024", "--no-preview"]


def _farm(*args):
    return subprocess.run([sys.executable, str(ROOT / "farm"), *map(str, args)], capture_output=True, text=True,
                          timeout=60)


def _photos(folder, names):
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"not really a photo")
    return folder


def _batch_module():
    spec = importlib.util.spec_from_file_location("_batch_for_farm_test", ROOT / "batch.py")
    batch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(batch)
    return batch


def test_plan_is_deterministic_and_a_replan_is_a_no_op(tmp_path):
    src = _photos(tmp_path / "in", [f"p{i}.png" for i in range(7)])
    out = tmp_path / "out"
    first = _farm("plan", "--input", src, "--output", out, "--chunk", "3", *OPTS)
    assert first.returncode == 0 and "plan new: 7 photo(s) in 3 chunk(s) of 3" in first.stdout, first.stderr
    text = (out / ".farm" / "manifest.json").read_text()
    m = json.loads(text)
    assert m["chunks"] == [["p0.png", "p1.png", "p2.png"], ["p3.png", "p4.png", "p5.png"], ["p6.png"]]
    assert m["batch_args"] == OPTS and m["formats"] == ["glb"]
    again = _farm("plan", "--input", src, "--output", out, "--chunk", "3", *OPTS)
    assert again.returncode == 0 and "plan same" in again.stdout
    assert (out / ".farm" / "manifest.json").read_text() == text  # byte for byte
    # a photo added later: the plan grows, the options stay
    (src / "p7.png").write_bytes(b"x")
    grown = _farm("plan", "--input", src, "--output", out, "--chunk", "3", *OPTS)
    assert "plan updated: 8 photo(s)" in grown.stdout
    assert list(out.iterdir()) == [out / ".farm"]  # planning writes nothing else


def test_other_options_need_replan_and_bad_input_is_one_line(tmp_path):
    src = _photos(tmp_path / "in", ["a.png", "b.jpg"])
    out = tmp_path / "out"
    assert _farm("plan", "--input", src, "--output", out, *OPTS).returncode == 0
    other = _farm("plan", "--input", src, "--output", out, "--format", "blend")
    assert other.returncode == 2 and "planned with other batch options" in other.stderr and "--replan" in other.stderr
    assert _farm("plan", "--input", src, "--output", out, "--format", "blend", "--replan").returncode == 0
    for args, msg in ((["--format", "obj"], "--format 'obj': choose from"),
                      (["--texture", "999"], "invalid choice"),
                      (["--mocap", tmp_path / "none.bvh"], "file not found")):
        proc = _farm("plan", "--input", src, "--output", out, "--replan", *args)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) <= 3, proc.stderr
        assert msg in proc.stderr, proc.stderr
    for cmd, msg in ((["status", "--output", tmp_path / "nothing"], "no farm plan there"),
                     (["plan", "--input", tmp_path / "missing", "--output", out], "no such folder"),
                     (["plan", "--input", _photos(tmp_path / "empty", []), "--output", tmp_path / "o2"], "no photos"),
                     (["task", "--output", out, "--chunk", "9"], "the plan has chunks 0 to 0")):
        proc = _farm(*cmd)
        assert proc.returncode == 2 and msg in proc.stderr and "Traceback" not in proc.stderr, (cmd, proc.stderr)


def test_photos_listed_as_the_batch_lists_them_and_clashing_names_refused(tmp_path):
    names = ["b.PNG", "a.jpg", "a_mask.png", ".hidden.png", "notes.txt", "c d.webp", "e.tiff"]
    src = _photos(tmp_path / "in", names)
    batch = _batch_module()
    assert [Path(p).name for p in batch.collect_photos(str(src), (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff"))] \
        == mf.list_photos(str(src))
    for stem in ("Me", "ME", "é", "e\u0301", "Straße"):
        assert mf.output_key(stem) == batch.output_key(stem)
    _photos(src, ["A.png"])  # a.jpg and A.png: one folder on Windows and macOS
    proc = _farm("plan", "--input", src, "--output", tmp_path / "out")
    assert proc.returncode == 2 and "would share the result folder" in proc.stderr


def test_path_options_are_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = mf.absolute_batch_args(["--mocap", "a.bvh", "b.bvh", "--stack", "--smpl=m.npz", "--models-dir", "models",
                                   "--texture", "1024"])
    assert args == ["--mocap", str(tmp_path / "a.bvh"), str(tmp_path / "b.bvh"), "--stack",
                    f"--smpl={tmp_path / 'm.npz'}", "--models-dir", str(tmp_path / "models"), "--texture", "1024"]


def test_result_complete_needs_every_file_and_format(tmp_path):
    d = tmp_path / "p"
    d.mkdir()
    assert not mf.result_complete(str(tmp_path), "p.png", ["glb"])
    (d / "report.json").write_text(json.dumps({"files": ["p.glb", "report.json"]}))
    assert not mf.result_complete(str(tmp_path), "p.png", ["glb"])  # p.glb is missing
    (d / "p.glb").write_bytes(b"glTF")
    assert mf.result_complete(str(tmp_path), "p.png", ["glb"])
    assert not mf.result_complete(str(tmp_path), "p.png", ["blend", "glb"])  # planned with more formats


def test_batch_lines_parsed_by_known_names():
    names = ["a.png", "a b (1).png", "x: y.png"]
    assert parse_line("ok a b (1).png (12.5 s): quality good, 4008 vertices", names) == \
        ("ok", "a b (1).png", 12.5, "quality good, 4008 vertices")
    assert parse_line("FAILED x: y.png (0.7 s): 'x: y.png' is not an image", names) == \
        ("failed", "x: y.png", 0.7, "'x: y.png' is not an image")
    assert parse_line("FAILED a.png: its output folder 'a' is already used", names)[3].startswith("its output")
    assert parse_line("charphoto: 1 of 2 photo(s) done", names) is None


def test_blender_executable_or_launcher(tmp_path):
    cmd = batch_command("/opt/blender-4.5/blender", batch_script="/ext/batch.py")
    assert cmd == ["/opt/blender-4.5/blender", "-b", "--factory-startup", "--python-exit-code", "1", "--python",
                   "/ext/batch.py", "--"]
    assert batch_command('"/opt/Blender 4.5/blender.exe"', "b.py")[:3] == ["/opt/Blender 4.5/blender.exe", "-b",
                                                                         "--factory-startup"]
    assert batch_command("tools/charphoto") == ["tools/charphoto"]
    wrapped = "apptainer exec b.sif blender -b --python /ext/batch.py --"
    assert batch_command(wrapped) == wrapped.split()
    spaced = tmp_path / "my tools" / "charphoto"
    spaced.parent.mkdir()
    spaced.write_text("")
    assert batch_command(str(spaced)) == [str(spaced)]


def test_array_spec():
    assert array_spec([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"
    assert array_spec([3], 2) == "3%2"


def test_slurm_script_honours_the_options(tmp_path):
    src = _photos(tmp_path / "in", [f"p{i}.png" for i in range(5)])
    out = tmp_path / "out"
    proc = _farm("slurm", "--input", src, "--output", out, "--chunk", "2", "--partition", "gpu", "--time", "1:30:00",
                 "--cpus-per-task", "4", "--mem", "8G", "--concurrency", "2", "--sbatch=--account=crowd",
                 "--sbatch", "#SBATCH --qos=low", "--blender", "/opt/blender/blender", "--no-submit", *OPTS)
    assert proc.returncode == 0, proc.stderr
    script = (out / ".farm" / "slurm-array.sh").read_text()
    for line in ("#SBATCH --partition=gpu", "#SBATCH --time=1:30:00", "#SBATCH --cpus-per-task=4",
                 "#SBATCH --mem=8G", "#SBATCH --array=0-2%2", "#SBATCH --account=crowd", "#SBATCH --qos=low",
                 f"#SBATCH --output={out}/.farm/logs/slurm-%A_%a.out"):
        assert line in script.splitlines(), line
    assert '--chunk "${SLURM_ARRAY_TASK_ID}"' in script and "--blender /opt/blender/blender --threads 4" in script
    assert "--account=crowd" in (out / ".farm" / "slurm-collect.sh").read_text()
    bad = _farm("slurm", "--output", out, "--time", "soon", "--no-submit")
    assert bad.returncode == 2 and "--time 'soon'" in bad.stderr
    bad = _farm("slurm", "--output", out, "--sbatch", "account=x", "--no-submit")
    assert bad.returncode == 2 and "give an sbatch option" in bad.stderr


def test_openjd_template_names_every_chunk(tmp_path):
    src = _photos(tmp_path / "in", [f"p{i}.png" for i in range(5)])
    out = tmp_path / "out"
    proc = _farm("openjd", "--input", src, "--output", out, "--chunk", "2", "--blender", "/opt/blender/blender", *OPTS)
    assert proc.returncode == 0, proc.stderr
    text = (out / ".farm" / "openjd-job.yaml").read_text()
    assert "specificationVersion: 'jobtemplate-2023-09'" in text and 'range: "0-2"' in text
    assert '- "{{Task.Param.Chunk}}"' in text and '- "{{Param.Blender}}"' in text
    params = json.loads((out / ".farm" / "openjd-params.json").read_text())
    assert params["Blender"] == "/opt/blender/blender" and params["Output"] == str(out)


def test_a_blender_that_cannot_start_is_one_line(tmp_path):
    src = _photos(tmp_path / "in", ["a.png"])
    out = tmp_path / "out"
    assert _farm("plan", "--input", src, "--output", out, *OPTS).returncode == 0
    proc = _farm("task", "--output", out, "--chunk", "0", "--blender", tmp_path / "no" / "blender")
    assert proc.returncode == 2 and "cannot start it" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    state = json.loads((out / ".farm" / "tasks" / "chunk-0000.json").read_text())
    assert state["state"] == "failed" and not list(out.glob(".a.partial-*"))
    assert sorted(p.name for p in (out / ".farm").iterdir()) == ["logs", "manifest.json", "tasks"]  # no inputs/


def test_nothing_left_to_submit_still_writes_the_summary(tmp_path):
    src = _photos(tmp_path / "in", ["a.png", "b.png"])
    out = tmp_path / "out"
    assert _farm("plan", "--input", src, "--output", out, *OPTS).returncode == 0
    for stem in ("a", "b"):  # results as the batch leaves them
        (out / stem).mkdir()
        (out / stem / f"{stem}.glb").write_bytes(b"glTF")
        (out / stem / "report.json").write_text(json.dumps({"files": [f"{stem}.glb", "report.json"],
                                                            "quality": {"verdict": "good"}, "total_seconds": 9.5}))
    proc = _farm("slurm", "--output", out, "--wait")  # no sbatch needed: nothing is submitted
    assert proc.returncode == 0 and "nothing to submit" in proc.stdout, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"]["done"] == 2 and summary["verdicts"] == {"good": 2}
    assert summary["timings"]["photo_seconds_mean"] == 9.5

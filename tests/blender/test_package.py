"""The packaged extension: Blender's validator accepts the zip, Blender installs and enables it, and
the package command names the problem when the manifest is broken or a wheel is missing."""

import json
import subprocess
import sys

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _package(*args, cwd=ROOT):
    # each Blender version packages and validates with the validator of its own bpy wheel
    return subprocess.run([sys.executable, str(ROOT / "tools" / "package.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    proc = _package("--platforms", "linux-x64", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    zips = list(out.glob("*.zip"))
    assert len(zips) == 1 and "valid" in proc.stdout
    return zips[0]


def test_zip_installs_through_blenders_extension_machinery(linux_zip, tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "fixtures" / "install_extension_zip.py"),
                           str(linux_zip), str(tmp_path)], capture_output=True, text=True, timeout=600)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")), None)
    assert line, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = json.loads(line[len("RESULT "):])
    assert res["install"] == ["FINISHED"] and res["enabled"]
    assert res["module_file"].startswith(str(tmp_path))  # the installed copy, not the source tree
    assert res["operator"] and res["menu_entry"] == 1
    assert res["preferences"] == ["models_dir", "smpl_file", "threads"]
    assert "onnxruntime" in res["wheel_site_entries"] and "numpy" not in res["wheel_site_entries"]
    assert res["isolated_import"].startswith("1.18.1 " + str(tmp_path)), res["isolated_import"]
    assert not res["after_disable_operator"] and res["after_disable_menu_entry"] == 0
    assert {"assets/anny/anny.npz", "assets/blazepose/pose_landmark_full.onnx"} <= set(res["verified_assets"])


def test_zip_leaves_out_dev_files(linux_zip):
    import zipfile

    names = zipfile.ZipFile(linux_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "LICENSE" in names
    for prefix in ("tests/", "tools/", ".ci/", "requirements/", ".git/", ".venv"):
        assert not any(n.startswith(prefix) for n in names), prefix
    wheels = [n for n in names if n.startswith("wheels/")]
    assert wheels and not any("numpy" in w for w in wheels)
    for shipped in ("assets/anny/PROVENANCE.json", "assets/blazepose/PROVENANCE.json", "licenses/Apache-2.0.txt",
                    "licenses/CC0-1.0.md", "licenses/NOTICE"):
        assert shipped in names, shipped


def test_broken_manifest_is_named(tmp_path):
    broken = tmp_path / "blender_manifest.toml"
    text = (ROOT / "blender_manifest.toml").read_text().replace('blender_version_min = "4.5.0"', "")
    broken.write_text(text)
    proc = _package("--manifest", str(broken), "--out", str(tmp_path / "out"), "--offline")
    assert proc.returncode != 0
    assert "blender_version_min" in proc.stderr
    broken.write_text(text + "\nthis is = = not toml\n")
    proc = _package("--manifest", str(broken), "--out", str(tmp_path / "out"), "--offline")
    assert proc.returncode != 0 and "not valid TOML" in proc.stderr


def test_invalid_manifest_value_is_named_by_blenders_validator(tmp_path):
    bad = tmp_path / "blender_manifest.toml"
    bad.write_text((ROOT / "blender_manifest.toml").read_text().replace('type = "add-on"', 'type = "plugin"'))
    proc = _package("--manifest", str(bad), "--out", str(tmp_path / "out"))
    assert proc.returncode != 0 and "type" in proc.stderr


def test_missing_wheel_is_named(tmp_path):
    proc = _package("--offline", "--wheel-cache", str(tmp_path / "empty"), "--out", str(tmp_path / "out"))
    assert proc.returncode != 0
    assert "missing wheel: onnxruntime==1.18.1 for linux-x64" in proc.stderr

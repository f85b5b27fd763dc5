"""The packaged extension, on this tier's Blender (4.5, 5.2 or 5.3): the zips for every platform are built and
accepted by this Blender's own validator and carry wheels for both Pythons; the linux zip installs through
Blender's extension operator into an interpreter that has only what a Blender download has, imports every
bundled package from its own wheels, and its Add operator turns a rendered photo into a character that
Blender deforms exactly as numpy skinning says; the package command names a broken manifest or a missing
wheel."""

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
import package  # noqa: E402  (tools/package.py: its pin and wheel-tag rules)

PLATFORMS = ("linux-x64", "windows-x64", "macos-arm64")
PYTHON = f"{sys.version_info[0]}.{sys.version_info[1]}"


def _package(*args, cwd=ROOT):
    # each Blender version packages and validates with the validator of its own bpy wheel
    return subprocess.run([sys.executable, str(ROOT / "tools" / "package.py"), *args],
                          capture_output=True, text=True, cwd=cwd, timeout=900)


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    """The zips of every platform: those tools/run_tests.sh built once for all tiers (CHARPHOTO_TEST_ZIPS, with
    Blender 4.5's tools, as `make package-all` does), so every Blender installs the very same zip; built here
    with this tier's Blender when the file runs on its own."""
    import os

    shared = os.environ.get("CHARPHOTO_TEST_ZIPS")
    if shared:
        out = Path(shared)
    else:
        out = tmp_path_factory.mktemp("dist")
        proc = _package("--platforms", ",".join(PLATFORMS), "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.count(" valid") == len(PLATFORMS), proc.stdout
    found = {p: next(out.glob(f"*-{p.replace('-', '_')}.zip"), None) for p in PLATFORMS}
    assert all(found.values()), (out, found)
    return found


def _manifest(zpath):
    import tomllib

    with zipfile.ZipFile(zpath) as z:
        return tomllib.loads(z.read("blender_manifest.toml").decode()), z.namelist()


@pytest.mark.parametrize("platform", PLATFORMS)
def test_every_platform_zip_is_valid_and_covers_both_pythons(zips, platform):
    manifest, names = _manifest(zips[platform])
    assert manifest["platforms"] == [platform]
    wheels = [w.removeprefix("./") for w in manifest["wheels"]]
    assert sorted(wheels) == sorted(n for n in names if n.startswith("wheels/") and n.endswith(".whl"))
    pins = package.read_pins(package.WHEELS_TXT)
    for python in ("3.11", "3.13"):
        want = package.pins_for(pins, platform, python)
        assert len(want) >= 9  # runtime.txt's six packages and the three small ones they import (wheels.txt)
        for name, version in want:
            fits = [w for w in wheels if Path(w).name.startswith(f"{package.normalise(name)}-{version}-")
                    and package.python_fits(w, python)]
            assert len(fits) == 1, (platform, python, name, version, fits)
            if name in ("onnxruntime", "scipy", "scikit-image", "pillow", "xatlas", "fast-simplification"):
                assert f"-cp{python.replace('.', '')}-" in fits[0]  # compiled: its own Python's build
    assert not any("numpy" in w for w in wheels)
    # and this tier's Blender accepts it
    proc = _package("--validate", str(zips[platform]))
    assert proc.returncode == 0 and "valid for Blender" in proc.stdout, proc.stderr


@pytest.fixture(scope="module")
def installed(zips, rendered_photos, tmp_path_factory):
    user = tmp_path_factory.mktemp("blender-user")
    photo = next(p for p in rendered_photos if p["name"] == "a_pose_average")["photo"]
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "fixtures" / "install_extension_zip.py"),
                           str(zips["linux-x64"]), str(user), photo], capture_output=True, text=True, timeout=1200)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")), None)
    assert line, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(line[len("RESULT "):]), user


def test_zip_installs_through_blenders_extension_operator(installed):
    res, user = installed
    assert res["python"].startswith(PYTHON + ".")
    assert res["preinstalled"] == []  # the session had none of the bundled packages of its own
    assert res["install"] == ["FINISHED"] and res["enabled"]
    assert res["module_file"].startswith(str(user))  # the installed copy, not the source tree
    assert res["operator"] and res["menu_entry"] == 1
    assert res["preferences"] == ["models_dir", "smpl_file", "threads"]
    assert {"assets/anny/anny.npz", "assets/blazepose/pose_landmark_full.onnx"} <= set(res["verified_assets"])
    assert not res["after_disable_operator"] and res["after_disable_menu_entry"] == 0


def test_installed_wheels_are_this_pythons_and_suffice(installed):
    res, user = installed
    assert res["wheel_site"].endswith(f"python{PYTHON}/site-packages")
    entries = res["wheel_site_entries"]
    assert "numpy" not in entries and not any(e.startswith("numpy") for e in entries)
    want = dict(package.pins_for(package.read_pins(package.WHEELS_TXT), "linux-x64", PYTHON))
    for name, version in want.items():  # exactly this Python's pins were unpacked
        assert f"{package.normalise(name)}-{version}.dist-info" in {e.lower() for e in entries}, name
    assert res["onnxruntime"] == want["onnxruntime"]
    for name, path in res["imported_from"].items():  # imported from the extension's wheels, not elsewhere
        assert path.startswith(res["wheel_site"]), (name, path)


def test_installed_add_operator_builds_a_character_blender_deforms_like_numpy(installed):
    res, user = installed
    assert res["add"] == ["FINISHED"], res["add"]
    assert all(f.startswith(str(user)) for f in res["core_files"])  # the pipeline ran from the installed copy
    assert res["objects"] == ["ARMATURE", "CAMERA", "MESH"]
    assert res["vertices"] > 1000 and res["bones"] > 20 and res["max_influences"] <= 4
    assert res["weight_sum_error"] < 1e-5
    assert res["moved"] > 0.1  # the pose really deformed the mesh
    assert res["deform_error_blender_pose"] < 1e-4, res["deform_error_blender_pose"]
    assert res["deform_error_core_pose"] < 1e-4, res["deform_error_core_pose"]


def test_zip_leaves_out_dev_files(zips):
    names = zipfile.ZipFile(zips["linux-x64"]).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names and "LICENSE" in names
    for prefix in ("tests/", "tools/", ".ci/", "requirements/", ".git/", ".venv"):
        assert not any(n.startswith(prefix) for n in names), prefix
    for shipped in ("assets/anny/PROVENANCE.json", "assets/blazepose/PROVENANCE.json", "licenses/Apache-2.0.txt",
                    "licenses/CC0-1.0.md", "licenses/NOTICE"):
        assert shipped in names, shipped


def test_zip_missing_a_python_is_named(zips, tmp_path):
    """A zip whose manifest lists no cp313 onnxruntime is refused by the coverage check."""
    import tomllib

    src = zips["windows-x64"]
    bad = tmp_path / src.name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bad, "w") as zout:
        text = zin.read("blender_manifest.toml").decode()
        manifest = tomllib.loads(text)
        drop = next(w for w in manifest["wheels"] if "onnxruntime" in w and "cp313" in w)
        for item in zin.infolist():
            if item.filename == drop.removeprefix("./"):
                continue
            data = zin.read(item.filename)
            if item.filename == "blender_manifest.toml":
                data = text.replace(f'  "{drop}",\n', "").encode()
            zout.writestr(item, data)
    proc = _package("--validate", str(bad))
    assert proc.returncode != 0 and "onnxruntime" in proc.stderr and "Python 3.13" in proc.stderr, proc.stderr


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
    assert "missing wheel: onnxruntime==1.18.1 for linux-x64 (cp311" in proc.stderr

"""The environments and the package agree on every version, pins differ between Pythons only where the
requirement files say so with a marker, each Blender line has its own bpy and numpy major, and nothing
ships numpy."""

import re
from pathlib import Path

from packaging.markers import Marker

ROOT = Path(__file__).resolve().parents[2]
REQ = ROOT / "requirements"
# environment -> (Python, Blender line, requirement files); the Makefile builds exactly these
ENVS = {".venv": ("3.11", "4.5", ["dev-bpy45.txt", "oracle.txt"]),
        ".venv52": ("3.13", "5.2", ["dev-bpy52.txt"]),
        ".venv53": ("3.13", "5.3", ["dev-bpy53.txt"])}
PLATFORMS = {"linux-x64": "linux", "windows-x64": "win32", "macos-arm64": "darwin"}


def _lines(path):
    """(name, version, marker or None, file name) for every pin, following -r includes."""
    out = []
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("-r "):
            out += _lines(path.parent / line[3:].strip())
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([^;\s]+)\s*(?:;\s*(\S.*))?", line)
        assert m, f"{path.name}: '{line}' is not an exact pin"
        out.append((re.sub(r"[-_.]+", "-", m.group(1)).lower(), m.group(2), m.group(3), path.name))
    return out


def _pins(files, python, platform="linux"):
    """name -> version for one Python and platform; a package pinned twice there must agree."""
    env = {"python_version": python, "sys_platform": platform}
    pins = {}
    for f in files:
        for name, version, marker, src in _lines(REQ / f):
            if marker is not None and not Marker(marker).evaluate(env):
                continue
            assert pins.setdefault(name, (version, src))[0] == version, (
                f"{name}: {version} in {src} but {pins[name][0]} in {pins[name][1]} (Python {python}, {platform})")
    return {k: v for k, (v, _) in pins.items()}


def test_every_requirement_is_an_exact_pin():
    # tools-*.txt are isolated tool environments (e.g. tensorflow for model conversion): not co-installed
    files = sorted(f for f in REQ.glob("*.txt") if not f.name.startswith("tools-"))
    assert {f.name for f in files} >= {"runtime.txt", "wheels.txt", "dev-common.txt", "oracle.txt",
                                       "dev-bpy45.txt", "dev-bpy52.txt", "dev-bpy53.txt"}
    for f in files:
        _lines(f)


def test_one_version_per_package_except_where_a_marker_splits_it():
    """bpy and numpy belong to a Blender line; everything else has one version in every environment unless
    runtime.txt pins it per Python with a marker (onnxruntime, xatlas: the Windows runtime of Blender 4.5)."""
    marked = {name for name, _, marker, _ in _lines(REQ / "runtime.txt") if marker}
    assert marked == {"onnxruntime", "xatlas"}
    seen = {}
    for env, (python, _, files) in ENVS.items():
        for name, version in _pins(files, python).items():
            if name in ("bpy", "numpy") or name in marked:
                continue
            assert seen.setdefault(name, (version, env))[0] == version, (
                f"{name}: {version} in {env} but {seen[name][0]} in {seen[name][1]}")


def test_blender_lines_bpy_and_numpy():
    pins = {env: _pins(files, python) for env, (python, _, files) in ENVS.items()}
    for env, (_, line, _) in ENVS.items():
        assert pins[env]["bpy"].startswith(line + "."), (env, pins[env]["bpy"])
    assert pins[".venv"]["numpy"].startswith("1.26.")                       # Blender 4.5's numpy 1
    assert all(pins[e]["numpy"].startswith("2.") for e in (".venv52", ".venv53"))  # Blender 5.x's numpy 2
    makefile = (ROOT / "Makefile").read_text()
    for env, (python, _, files) in ENVS.items():
        assert f"tools/devenv.sh {python} {env} " + " ".join(f"requirements/{f}" for f in files) in makefile, env


def test_every_environment_runs_what_ships():
    for env, (python, _, files) in ENVS.items():
        runtime, have = _pins(["runtime.txt"], python), _pins(files, python)
        assert runtime.items() <= have.items(), env


def test_wheels_never_include_numpy_and_cover_the_runtime_on_every_platform_and_python():
    for platform in PLATFORMS.values():
        for python in ("3.11", "3.13"):
            wheels, runtime = _pins(["wheels.txt"], python, platform), _pins(["runtime.txt"], python, platform)
            assert "numpy" not in wheels
            assert runtime.items() <= wheels.items()
            assert {"onnxruntime", "scipy", "scikit-image", "pillow", "xatlas"} <= wheels.keys()
            assert "trimesh" not in wheels  # no shipped module imports it: it is the tests' oracle only


def test_onnxruntime_per_python():
    """1.18.1 for Blender 4.5 (see runtime.txt and the README); a release with cp313 wheels on 3.13."""
    for platform in PLATFORMS.values():
        assert _pins(["runtime.txt"], "3.11", platform)["onnxruntime"] == "1.18.1"
        v313 = tuple(map(int, _pins(["runtime.txt"], "3.13", platform)["onnxruntime"].split(".")))
        assert v313 >= (1, 20)  # the first onnxruntime with cp313 wheels

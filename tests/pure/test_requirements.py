"""The environments and the package agree on every version, and nothing ships numpy."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REQ = ROOT / "requirements"


def _pins(path):
    pins = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith("-r "):
            pins.update(_pins(path.parent / line[3:].strip()))
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==(\S+)", line)
        assert m, f"{path.name}: '{line}' is not an exact pin"
        name = re.sub(r"[-_.]+", "-", m.group(1)).lower()
        assert name not in pins or pins[name] == m.group(2), f"{path.name}: {name} pinned twice, differently"
        pins[name] = m.group(2)
    return pins


def test_every_requirement_is_an_exact_pin_and_they_agree():
    # tools-*.txt are isolated tool environments (e.g. tensorflow for model conversion): not co-installed
    files = sorted(f for f in REQ.glob("*.txt") if not f.name.startswith("tools-"))
    assert len(files) >= 5
    seen = {}
    for f in files:
        for name, version in _pins(f).items():
            if name == "bpy":  # one per Blender version, checked below
                continue
            assert seen.setdefault(name, (version, f.name))[0] == version, (
                f"{name}: {version} in {f.name} but {seen[name][0]} in {seen[name][1]}")


def test_blender_versions_and_numpy():
    dev, dev45 = _pins(REQ / "dev.txt"), _pins(REQ / "dev-bpy45.txt")
    assert dev["bpy"] == "5.0.1" and dev45["bpy"].startswith("4.5.")
    assert int(dev["numpy"].split(".")[0]) < 2 and dev["numpy"] == dev45["numpy"]
    oracle = _pins(REQ / "oracle.txt")
    base, base45 = ({k: v for k, v in d.items() if k != "bpy"} for d in (dev, dev45))
    assert base.items() <= base45.items()  # Blender 4.5 runs on the same runtime and tools
    assert base45.items() <= (base | oracle).items()  # and whatever else it has, .venv has at that pin


def test_wheels_never_include_numpy_and_cover_the_runtime():
    wheels, runtime = _pins(REQ / "wheels.txt"), _pins(REQ / "runtime.txt")
    assert "numpy" not in wheels
    assert runtime.items() <= wheels.items()

#!/usr/bin/env python3
"""Build the extension zip(s) with their platform wheels, then validate each with Blender's own tool.

    .venv/bin/python tools/package.py [--platforms linux-x64,windows-x64,macos-arm64] [--out dist]
                                      [--offline] [--wheel-cache DIR] [--manifest FILE]

For each platform: the wheels named in requirements/wheels.txt (never numpy: Blender ships its own) are
fetched for CPython 3.11 on that platform into a cache, the source tree is staged with a manifest that
lists exactly those wheels and that platform, and Blender's extension CLI (``blender_ext.py`` from the
bpy wheel's ``bl_pkg`` add-on) builds and validates the zip. Any problem ends the command with one line
naming it and a non-zero exit.
"""

import argparse
import glob
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_CACHE = os.path.join(os.path.expanduser(os.environ.get("CHARPHOTO_CACHE", "~/.cache/charphoto")), "platform-wheels")

# pip platform tags each Blender platform accepts (newest first where pip needs several).
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (14, 13, 12, 11)] + [f"macosx_{v}_0_universal2" for v in (14, 13, 12, 11)]
    + ["macosx_10_9_universal2"],
}
# Top-level source entries that never go into the package (the manifest's [build] excludes the rest).
STAGE_SKIP = {".git", "build", "dist", "out", "wheels", "tests", "tools", ".ci", "requirements", "__pycache__"}


class PackageError(Exception):
    pass


def read_pins(path):
    """(name, version) pairs from a requirements file, following ``-r`` includes."""
    pins = []
    with open(path, encoding="utf-8") as f:
        for raw in f:
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            if line.startswith("-r "):
                pins += read_pins(os.path.join(os.path.dirname(path), line[3:].strip()))
                continue
            m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([A-Za-z0-9_.+\-]+)", line)
            if not m:
                raise PackageError(f"{os.path.relpath(path, ROOT)}: '{line}' is not an exact pin (name==version)")
            pins.append((m.group(1), m.group(2)))
    return pins


def normalise(name):
    return re.sub(r"[-_.]+", "_", name).lower()


def load_manifest(path):
    try:
        with open(path, "rb") as f:
            manifest = tomllib.load(f)
    except FileNotFoundError:
        raise PackageError(f"manifest not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise PackageError(f"{os.path.basename(path)} is not valid TOML: {err}") from None
    for key in ("schema_version", "id", "version", "name", "type", "blender_version_min", "license", "maintainer"):
        if key not in manifest:
            raise PackageError(f"{os.path.basename(path)}: required field '{key}' is missing")
    return manifest


def blender_ext_cli():
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise PackageError("the bpy wheel is not installed in this Python: run 'make env' and use .venv/bin/python")
    hits = glob.glob(os.path.join(spec.submodule_search_locations[0], "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not hits:
        raise PackageError("Blender's extension tool (bl_pkg/cli/blender_ext.py) was not found in the bpy wheel")
    return hits[0]


def fetch_wheels(pins, platform, cache, offline):
    """Wheel paths for ``pins`` on ``platform``, downloaded into ``cache`` unless already there."""
    tags = PLATFORM_TAGS[platform]
    found = []
    for name, version in pins:
        if normalise(name) == "numpy":
            raise PackageError("requirements/wheels.txt names numpy: Blender ships its own, never bundle it")
        def matching():
            pat = os.path.join(cache, f"{normalise(name)}-{version}-*.whl")
            hits = [w for w in glob.glob(pat, recursive=False) if _wheel_fits(w, tags)]
            return sorted(hits)
        hits = matching()
        if not hits and not offline:
            cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
                   "--implementation", "cp", "--python-version", "3.11", "-d", cache, f"{name}=={version}"]
            for t in tags:
                cmd += ["--platform", t]
            subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            hits = matching()
        if not hits:
            raise PackageError(f"missing wheel: {name}=={version} for {platform} (cp311, {tags[0]}) "
                               f"is not in {cache}{' (offline)' if offline else ' and pip could not fetch it'}")
        found.append(hits[0])
    return found


def _wheel_fits(path, tags):
    parts = os.path.basename(path)[:-4].split("-")
    py, abi, plat = parts[-3], parts[-2], parts[-1]
    if plat == "any":
        return True
    if not (("cp311" in py.split(".")) or py.startswith("py3") or "abi3" in abi):
        return False
    return any(t in plat.split(".") for t in tags)


def source_files():
    """The files that make up the extension: what git tracks (so a developer's untracked folders never
    ship), less the top-level entries that are development-only."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
        files = [f for f in out.decode().split("\0") if f]
    except (OSError, subprocess.CalledProcessError):
        raise PackageError("the package is built from the files git tracks, but git ls-files failed here") from None
    keep = []
    for f in files:
        top = f.split("/", 1)[0]
        if top in STAGE_SKIP or top.startswith(".") or top in ("Makefile", "README.md") or f == "blender_manifest.toml":
            continue
        if os.path.isfile(os.path.join(ROOT, f)):
            keep.append(f)
    return keep


def stage_source(stage, manifest_path, platform, wheels):
    if os.path.exists(stage):
        shutil.rmtree(stage)
    os.makedirs(stage)
    for rel in source_files():
        dst = os.path.join(stage, rel)
        os.makedirs(os.path.dirname(dst), exist_ok=True)
        shutil.copy2(os.path.join(ROOT, rel), dst)
    os.makedirs(os.path.join(stage, "wheels"))
    for w in wheels:
        shutil.copy2(w, os.path.join(stage, "wheels"))
    with open(manifest_path, encoding="utf-8") as f:
        text = f.read()
    text = re.sub(r"(?m)^platforms\s*=.*$", f'platforms = ["{platform}"]', text)
    listing = ",\n".join(f'  "./wheels/{os.path.basename(w)}"' for w in wheels)
    # wheels must sit in the top-level table, before the first [section]
    head, sep, tail = text.partition("\n[")
    text = head.rstrip() + f"\n\nwheels = [\n{listing},\n]\n" + sep + tail
    with open(os.path.join(stage, "blender_manifest.toml"), "w", encoding="utf-8") as f:
        f.write(text)


def run_cli(cli, args, what):
    proc = subprocess.run([sys.executable, cli] + args, capture_output=True, text=True)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0 or out.lower().startswith("error"):
        lines = [ln for ln in out.splitlines() if ln.strip()]
        raise PackageError(f"{what} failed: {' | '.join(lines[-3:]) or 'exit ' + str(proc.returncode)}")
    return out


def package(platforms, out_dir, cache, offline, manifest_path):
    manifest = load_manifest(manifest_path)
    unknown = [p for p in platforms if p not in PLATFORM_TAGS]
    if unknown:
        raise PackageError(f"unknown platform {unknown[0]!r}: choose from {', '.join(PLATFORM_TAGS)}")
    pins = read_pins(os.path.join(ROOT, "requirements", "wheels.txt"))
    cli = blender_ext_cli()
    os.makedirs(cache, exist_ok=True)
    os.makedirs(out_dir, exist_ok=True)
    zips = []
    for platform in platforms:
        wheels = fetch_wheels(pins, platform, cache, offline)
        stage = os.path.join(ROOT, "build", "package", platform, manifest["id"])
        stage_source(stage, manifest_path, platform, wheels)
        run_cli(cli, ["validate", stage], f"validating the staged {platform} source")
        zpath = os.path.join(out_dir, f"{manifest['id']}-{manifest['version']}-{platform.replace('-', '_')}.zip")
        if os.path.exists(zpath):
            os.remove(zpath)
        run_cli(cli, ["build", "--source-dir", stage, "--output-filepath", zpath], f"building the {platform} zip")
        run_cli(cli, ["validate", zpath], f"validating {os.path.basename(zpath)}")
        size = os.path.getsize(zpath) / 1e6
        print(f"package: {os.path.relpath(zpath, ROOT) if zpath.startswith(ROOT) else zpath} "
              f"({size:.1f} MB, {len(wheels)} wheels) valid")
        zips.append(zpath)
    return zips


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platforms", default="linux-x64", help="comma-separated: " + ", ".join(PLATFORM_TAGS))
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"))
    ap.add_argument("--wheel-cache", default=DEFAULT_CACHE)
    ap.add_argument("--offline", action="store_true", help="use only wheels already in the cache")
    ap.add_argument("--manifest", default=os.path.join(ROOT, "blender_manifest.toml"))
    args = ap.parse_args(argv)
    try:
        package([p.strip() for p in args.platforms.split(",") if p.strip()], os.path.abspath(args.out),
                args.wheel_cache, args.offline, args.manifest)
    except PackageError as err:
        print(f"package: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

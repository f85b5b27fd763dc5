"""Headless batch: build characters from one photo or a folder of photos.

    blender -b --factory-startup --python-exit-code 1 --python <extension folder>/batch.py -- \
        --input PHOTO_OR_FOLDER --output DIR [--format blend,glb,fbx] [--mocap FILE.bvh ...] [--stack]
        [--bone-names builtin|mixamo] [--path auto|builtin|learned] [--texture 2048] [--faces 40000] [--rest-pose A|T]
        [--models-dir DIR] [--smpl FILE] [--threads N] [--photo-pose] [--no-preview] [--preview-video]
        [--min-quality usable|good]

For each photo, ``DIR/<photo stem>/`` receives the requested files, ``preview.png`` (the photo beside the
character seen from the front and from behind) and ``report.json``. One line per photo on stdout (with the
self-check's verdict), a summary at the end. Exit code: 0 when every photo succeeded, 1 when some failed
(``--min-quality``: a verdict below it counts as failed), 2 for bad arguments.
``--python-exit-code 1`` (before ``--python``) makes Blender exit 1 too if Python fails before this script's
own handling starts. An internal error (a bug, not bad input) is one line naming a log file with its
traceback, under the extension's user folder (``error_log.py``).
The files of a photo are written into a staging folder under Blender's extension user folder first and moved
into place only when all of them exist, so a failed photo leaves nothing behind; an earlier result in the
same folder is replaced file by file (moved aside, the new files moved in, then deleted; put back on a
failure), and only the files its report lists are ever touched. Two photos whose stems differ only in letter case or Unicode
normalisation (``Me.jpg``, ``me.png``) would share one folder on Windows and macOS: the later one is refused,
on every system, so a batch's output means the same wherever it is copied.
``tools/charphoto`` runs this with the dev environment.
"""

import argparse
import atexit
import contextlib
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
import unicodedata

EXT_ID = "character_from_photo"
DEV_MODULE = f"bl_ext.charphoto_batch.{EXT_ID}"  # the package name of a development tree, see enable_extension
FORMATS = ("blend", "glb", "fbx")
HERE = os.path.dirname(os.path.abspath(__file__))


class _ArgumentError(Exception):
    pass


@contextlib.contextmanager
def _quiet(enabled=True):
    """Silence what Blender and its exporters print (render lines, GL notices, exporter logs) at the file
    descriptor level, so the batch's own one line per photo stays readable; ``--debug`` keeps it all."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [devnull]:
            os.close(fd)


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _ArgumentError(message)


def parse_args(argv):
    argv = argv[argv.index("--") + 1:] if "--" in argv else []
    ap = _Parser(prog="batch.py", description="Build rigged, textured characters from photos.")
    ap.add_argument("--input", required=True, help="a photo, or a folder of photos")
    ap.add_argument("--output", required=True, help="folder that receives one sub-folder per photo")
    ap.add_argument("--format", default="blend,glb", help="comma-separated: blend, glb, fbx")
    ap.add_argument("--mocap", nargs="*", default=[], help="BVH files applied as NLA strips")
    ap.add_argument("--stack", action="store_true",
                    help="put every --mocap clip at frame 1 (for blending) instead of one after another")
    ap.add_argument("--bone-names", default="builtin", choices=("builtin", "mixamo"),
                    help="bone names in the .glb/.fbx: the built-in ones, or Mixamo's (mixamorig:Hips, ...)")
    ap.add_argument("--rig", default="plain", choices=("plain", "rigify"),
                    help="the deform skeleton only, or Rigify controls (IK/FK) bound on top of it")
    ap.add_argument("--path", default="auto", choices=("auto", "builtin", "learned"))
    ap.add_argument("--texture", type=int, default=2048, choices=(1024, 2048, 4096))
    ap.add_argument("--faces", type=int, default=40000, help="target face count of the mesh")
    ap.add_argument("--rest-pose", default="A", choices=("A", "T"))
    ap.add_argument("--models-dir", default="", help="folder of learned ONNX models")
    ap.add_argument("--smpl", default="", help="your SMPL model file (learned path)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--photo-pose", action="store_true", help="leave the character in the photo's pose")
    ap.add_argument("--no-preview", action="store_true")
    ap.add_argument("--preview-video", action="store_true",
                    help="also write preview.mp4 (or .webp) and its frames: a rest-pose turntable, then each clip")
    ap.add_argument("--min-quality", default=None, choices=("usable", "good"),
                    help="count photos whose self-check verdict is below this as failed (no files kept)")
    ap.add_argument("--debug", action="store_true", help="print tracebacks of internal errors")
    args = ap.parse_args(argv)
    formats = [f.strip().lower() for f in args.format.split(",") if f.strip()]
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise _ArgumentError(f"--format {args.format!r}: choose from {', '.join(FORMATS)}")
    args.formats = formats
    for bvh in args.mocap:
        if not os.path.isfile(bvh):
            raise _ArgumentError(f"--mocap {bvh}: file not found")
    return args


def collect_photos(path, extensions):
    if os.path.isfile(path):
        return [path]
    if os.path.isdir(path):
        names = sorted(os.listdir(path))
        return [os.path.join(path, n) for n in names
                if os.path.splitext(n)[1].lower() in extensions and not os.path.splitext(n)[0].endswith("_mask")
                and not n.startswith(".")]
    raise _ArgumentError(f"--input {path}: no such file or folder")


def output_key(stem):
    """What two output folder names must differ in on every file system: ``os.path.normcase`` (Windows),
    then Unicode NFC and case folding (macOS and Windows compare names case- and normalisation-insensitively;
    ``normcase`` is the identity on macOS)."""
    return unicodedata.normalize("NFC", os.path.normcase(stem)).casefold()


def plan_outputs(photos):
    """[(photo, stem, refusal)]: the output folder stem of each photo, and a one-line refusal for a photo
    whose folder would be the same as an earlier photo's on some system (refusal '' otherwise)."""
    seen, plan = {}, []
    for photo in photos:
        name = os.path.basename(photo)
        stem = os.path.splitext(name)[0]
        first = seen.setdefault(output_key(stem), (name, stem))
        refusal = ""
        if first[0] != name:
            same = "is already used by" if first[1] == stem else f"would be the same folder as '{first[1]}' of"
            refusal = f"its output folder '{stem}' {same} {first[0]}; rename one of the photos."
        plan.append((photo, stem, refusal))
    return plan


def _error_log():
    """``error_log.py`` beside this script, loaded by its path: it works even if the extension cannot import."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_charphoto_error_log", os.path.join(HERE, "error_log.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def internal_error_line(err, package, what):
    """Log ``err`` with its traceback under the extension's user folder; return the one line to print."""
    log = _error_log()
    return log.internal_error_message(err, log.write_error_log(package or DEV_MODULE, err, what=what))


def check_output_dir(path):
    """The output folder exists (it is made) and can be written; nothing is written into it to find out."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise _ArgumentError(f"--output {path}: cannot write there ({err.strerror or err})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise _ArgumentError(f"--output {path}: cannot write there (permission denied)")


def enable_extension():
    """Enable this extension in the running Blender and return its package module.

    Installed: the folder above this file is one of Blender's extension repositories. Development tree:
    a temporary local repository whose only entry links to this folder, so the package is imported as
    ``bl_ext.<repo>.character_from_photo`` either way.
    """
    import bpy

    here = HERE
    parent = os.path.dirname(here)
    repos = bpy.context.preferences.extensions.repos
    module = None
    if os.path.basename(here) == EXT_ID:
        for repo in repos:
            if repo.enabled and os.path.normpath(repo.directory) == os.path.normpath(parent):
                module = f"bl_ext.{repo.module}.{EXT_ID}"
    if module is None:
        # a development tree: a throw-away repository under Blender's own user extension folder
        base = bpy.utils.user_resource("EXTENSIONS", path=".charphoto_batch", create=True)
        dev_repo = tempfile.mkdtemp(prefix="repo-", dir=base)
        os.symlink(here, os.path.join(dev_repo, EXT_ID), target_is_directory=True)
        repo = repos.new(name="charphoto_batch", module="charphoto_batch", custom_directory=dev_repo, source="USER")
        module = DEV_MODULE

        def _cleanup():
            try:
                repos.remove(repo)
            except (ReferenceError, RuntimeError):
                pass
            shutil.rmtree(dev_repo, ignore_errors=True)

        atexit.register(_cleanup)
    if module not in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_enable(module=module)
    return sys.modules[module]


def earlier_result(folder, errors, files_mod):
    """The files an earlier result of this batch in ``folder`` wrote (its report.json lists them), [] when there
    is no folder. Anything else is refused: a folder this batch did not write is never written into."""
    if not os.path.lexists(folder):
        return []
    report = os.path.join(folder, "report.json")
    listed = None
    if os.path.isdir(folder) and not os.path.islink(folder) and os.path.isfile(report):
        try:
            with open(report, encoding="utf-8") as f:
                doc = json.load(f)
            # a report that lists no files (damaged, or from an older batch) owns only itself
            listed = doc.get("files") if isinstance(doc.get("files"), list) else ["report.json"]
        except (OSError, ValueError, AttributeError):
            listed = None
    if not isinstance(listed, list):
        raise errors.InputError(f"{folder} already exists and is not an earlier result of this batch: "
                                "choose another --output folder or move it away.")
    return files_mod.listed_files(folder, listed)


def _refuse_overwrite(folder, names, old, errors):
    """A file of the new result whose name is taken by a file the earlier result did not write: refused."""
    taken = [n for n in names if n not in old and os.path.lexists(os.path.join(folder, n))]
    if taken:
        raise errors.InputError(f"{os.path.join(folder, taken[0])} is in the way of this photo's result and was "
                                "not written by this batch: move it away or choose another --output folder.")


def expected_files(stem, args):
    """The names a photo's result will have (checked against the user's files before the work starts)."""
    names = [f"{stem}.{fmt}" for fmt in args.formats] + [f"{stem}_texture.png", "report.json"]
    if not args.no_preview:
        names.append("preview.png")
    if args.preview_video:
        names += ["preview.mp4", "preview.webp", "preview.gif"]
    return names


QUALITY_ORDER = ("poor", "usable", "good")


def _verdict(report):
    return (report.get("quality") or {}).get("verdict", "usable")


def _check_quality(report, min_quality, errors):
    """--min-quality: a verdict below it fails the photo (an InputError, so nothing is left behind)."""
    if min_quality and QUALITY_ORDER.index(_verdict(report)) < QUALITY_ORDER.index(min_quality):
        why = "; ".join(report.get("quality", {}).get("warnings", [])[:3])
        raise errors.InputError(f"quality {_verdict(report)}, below --min-quality {min_quality}"
                                + (f": {why}" if why else ""))


def process_photo(pkg, photo, args, out_root):
    """Build one character; returns its report. Raises CharPhotoError for bad input.

    The files are written into a staging folder under Blender's extension user folder and moved into
    ``out_root/<stem>`` only when all of them exist (``output_files.install_result``: an earlier result is
    moved aside, then deleted, only once the new one is in; the user's own files there are never touched)."""
    import importlib

    pipeline = importlib.import_module(pkg.__name__ + ".pipeline")
    errors = importlib.import_module(pkg.__name__ + ".errors")
    scene_job = importlib.import_module(pkg.__name__ + ".scene.job")
    files_mod = importlib.import_module(pkg.__name__ + ".output_files")

    options = pipeline.Options(texture_size=args.texture, target_faces=args.faces, rest_pose=args.rest_pose,
                               path=args.path, models_dir=args.models_dir, smpl_file=args.smpl,
                               threads=args.threads)
    stem = os.path.splitext(os.path.basename(photo))[0]
    final = os.path.join(out_root, stem)
    old = earlier_result(final, errors, files_mod)  # before the work, so a refusal costs nothing
    _refuse_overwrite(final, expected_files(stem, args), old, errors)
    staging = files_mod.staging_dir(pkg.__name__, f"{stem[:40]}-")
    keep_staging = False
    try:
        partial = os.path.join(staging, "new")
        os.mkdir(partial)
        with _quiet(not args.debug):
            result = pipeline.run(photo, options)
        report = result.report
        _check_quality(report, args.min_quality, errors)  # before the build: a refused photo costs no export
        t0 = time.perf_counter()
        with _quiet(not args.debug):
            _, warnings = scene_job.build_and_export(result.character, partial, args.formats, mocap=args.mocap,
                                                     photo_pose=args.photo_pose,
                                                     preview_picture=not args.no_preview,
                                                     preview_video=args.preview_video,
                                                     mocap_stack=args.stack, bone_names=args.bone_names,
                                                     rig=args.rig)
        report["seconds"]["Building and exporting"] = round(time.perf_counter() - t0, 3)
        report["total_seconds"] = round(sum(report["seconds"].values()), 3)
        report["warnings"] += warnings
        # every file this result holds, one by one: a later run deletes these and only these
        report["files"] = sorted(files_mod.files_under(partial) + ["report.json"])
        old = earlier_result(final, errors, files_mod)  # as it is now, after the work
        _refuse_overwrite(final, report["files"], old, errors)
        report["replaced"] = old
        with open(os.path.join(partial, "report.json"), "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
        try:
            files_mod.install_result(partial, final, report["files"], old, staging)
        except files_mod.NotInstalledError:
            keep_staging = True  # the new result stays where the message says it is
            raise
        return report
    finally:
        if not keep_staging:
            shutil.rmtree(staging, ignore_errors=True)


def run_photos(pkg, args, photos):
    """Build every photo's character; one line per photo and a summary. Returns the exit code (0 or 1)."""
    errors = __import__(pkg.__name__ + ".errors", fromlist=["CharPhotoError"])
    done, failed = 0, 0
    verdicts = dict.fromkeys(("good", "usable", "poor"), 0)  # the closing line's count of each verdict
    t_all = time.perf_counter()
    for photo, stem, refusal in plan_outputs(photos):
        name = os.path.basename(photo)
        t0 = time.perf_counter()
        if refusal:
            failed += 1
            print(f"FAILED {name}: {refusal}", flush=True)
            continue
        try:
            report = process_photo(pkg, photo, args, args.output)
        except errors.CharPhotoError as err:
            failed += 1
            print(f"FAILED {name} ({time.perf_counter() - t0:.1f} s): {err}", flush=True)
            continue
        except Exception as err:  # a bug in this extension, not the user's input: logged with its traceback
            failed += 1
            line = internal_error_line(err, pkg.__name__, f"batch.py, photo {photo}")
            print(f"FAILED {name} ({time.perf_counter() - t0:.1f} s): {line}", flush=True)
            if args.debug:
                traceback.print_exc()
            continue
        done += 1
        verdicts[_verdict(report)] = verdicts.get(_verdict(report), 0) + 1
        extra = f", {len(report['warnings'])} warning(s): " + "; ".join(report["warnings"]) if report["warnings"] else ""
        print(f"ok {name} ({report['total_seconds']:.1f} s): quality {_verdict(report)}, "
              f"{report['vertices']} vertices, {report['bones']} bones"
              f" -> {os.path.join(args.output, stem)}{extra}", flush=True)
    counts = ", ".join(f"{n} {v}" for v, n in verdicts.items())
    print(f"charphoto: {done} of {len(photos)} photo(s) done, {failed} failed in {time.perf_counter() - t_all:.1f} s; "
          f"verdicts: {counts}", flush=True)
    return 0 if failed == 0 else 1


def main(argv=None):
    argv = sys.argv if argv is None else argv
    try:
        args = parse_args(argv)
        photos_ext = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")
        photos = collect_photos(args.input, photos_ext)
        if not photos:
            raise _ArgumentError(f"--input {args.input}: no photos (png, jpg, webp, tif) in that folder")
        check_output_dir(args.output)
    except _ArgumentError as err:
        print(f"charphoto: error: {err}", flush=True)
        return 2

    pkg = None
    try:
        with _quiet("--debug" not in argv):
            pkg = enable_extension()
        return run_photos(pkg, args, photos)
    except Exception as err:  # outside the per-photo handling (enabling the extension, say): still one line
        print(f"charphoto: {internal_error_line(err, pkg.__name__ if pkg else None, 'batch.py')}", flush=True)
        if args.debug:
            traceback.print_exc()
        return 1


def _exit(code):
    """Exit with ``code``. Under the bpy Python module (tools/charphoto) without C++ static destructors: bpy 4.5
    deadlocks in one at the exit of a process that generated a Rigify rig (``--rig rigify``); the results are
    installed and the Python exit handlers run first. A Blender binary exits its own way."""
    import bpy

    if bpy.app.binary_path:
        sys.exit(code)
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    _exit(main())

"""The plan of a farm batch: which photos, in which chunks, with which batch options.

The manifest is ``OUT/.farm/manifest.json``. It holds no time stamp and no host name, so planning the same
folder with the same options writes the same bytes (a re-plan is a no-op), and it is what every task reads:
the photo paths come from it alone. Photos are listed and ordered the way ``batch.py`` lists them, and
chunk ``i`` is photos ``[i*N, (i+1)*N)``.
"""

import json
import os
import socket
import threading
import unicodedata

from .errors import FarmError

VERSION = 1
PHOTO_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")  # batch.py's list
FARM_DIR = ".farm"  # hidden: the batch never takes a photo named ".x", so no result folder can clash with it
# Options the farm sets itself for every task, or that make no sense per chunk.
RESERVED = ("--input", "--output")
# Batch options whose values are paths: made absolute when planning, so every node reads the same file.
PATH_OPTIONS = ("--mocap", "--models-dir", "--smpl")


def farm_dir(out):
    return os.path.join(out, FARM_DIR)


def manifest_path(out):
    return os.path.join(farm_dir(out), "manifest.json")


def chunk_name(index):
    return f"chunk-{index:04d}"


def output_key(stem):
    """batch.output_key: what two result folder names must differ in on every file system."""
    return unicodedata.normalize("NFC", os.path.normcase(stem)).casefold()


def list_photos(folder):
    """The photo file names in ``folder``, in the batch's order and with its filters (no ``*_mask`` files,
    nothing hidden)."""
    try:
        names = sorted(os.listdir(folder))
    except OSError as err:
        raise FarmError(f"--input {folder}: cannot read it ({err.strerror or err})") from None
    return [n for n in names
            if os.path.splitext(n)[1].lower() in PHOTO_EXTENSIONS and not os.path.splitext(n)[0].endswith("_mask")
            and not n.startswith(".") and os.path.isfile(os.path.join(folder, n))]


def absolute_batch_args(args):
    """The batch options with the values of PATH_OPTIONS made absolute (``--opt value`` and ``--opt=value``;
    ``--mocap`` takes several values)."""
    out, current = [], None
    for a in args:
        if a.startswith("--"):
            name, eq, value = a.partition("=")
            if name in RESERVED:
                raise FarmError(f"{name}: the farm sets it itself (farm plan --input/--output)")
            current = name if name in PATH_OPTIONS else None
            if eq and current:
                a, current = f"{name}={os.path.abspath(value)}", None
            out.append(a)
        elif current:
            out.append(os.path.abspath(a))
            if current != "--mocap":
                current = None
        else:
            out.append(a)
    return out


def _formats(batch_args):
    """The --format list as the batch reads it (default blend,glb)."""
    value = "blend,glb"
    for i, a in enumerate(batch_args):
        if a == "--format" and i + 1 < len(batch_args):
            value = batch_args[i + 1]
        elif a.startswith("--format="):
            value = a.split("=", 1)[1]
    return sorted({f.strip().lower() for f in value.split(",") if f.strip()})


def build(input_dir, out, chunk_size, batch_args):
    """The manifest dict for ``input_dir``; refuses a folder without photos and photos that would share a
    result folder (the batch refuses the later of two in one run; across tasks both would be built)."""
    if chunk_size < 1:
        raise FarmError(f"--chunk {chunk_size}: give at least 1 photo per task")
    input_dir, out = os.path.abspath(input_dir), os.path.abspath(out)
    if not os.path.isdir(input_dir):
        raise FarmError(f"--input {input_dir}: no such folder")
    photos = list_photos(input_dir)
    if not photos:
        raise FarmError(f"--input {input_dir}: no photos (png, jpg, webp, tif) in that folder")
    seen = {}
    for name in photos:
        stem = os.path.splitext(name)[0]
        first = seen.setdefault(output_key(stem), name)
        if first != name:
            raise FarmError(f"{name} and {first} would share the result folder '{stem}': rename one of them")
    chunks = [photos[i:i + chunk_size] for i in range(0, len(photos), chunk_size)]
    return {"version": VERSION, "input": input_dir, "output": out, "chunk_size": chunk_size,
            "batch_args": absolute_batch_args(batch_args), "formats": _formats(batch_args),
            "photos": len(photos), "chunks": chunks}


def _dumps(manifest):
    return json.dumps(manifest, indent=1, ensure_ascii=False) + "\n"


def write_atomic(path, text):
    """Write ``text`` to ``path`` through a temporary file in the same folder: a reader (another node on the
    shared file system) sees the old or the new file, never half of one."""
    tmp = f"{path}.tmp-{socket.gethostname()}-{os.getpid()}-{threading.get_ident()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


_LABELS = {"input": "--input", "batch_args": "batch options", "chunk_size": "--chunk"}


def save(manifest, replan=False):
    """Write the manifest; returns 'new', 'same' or 'updated'. An existing plan made with other batch
    options is kept unless ``replan``: its results would not match the new options."""
    out = manifest["output"]
    path = manifest_path(out)
    old = load(out) if os.path.isfile(path) else None
    if old == manifest:
        return "same"
    if old is not None and not replan:
        for key in ("input", "batch_args", "chunk_size"):
            if old.get(key) != manifest[key]:
                raise FarmError(f"{out} was planned with other {_LABELS[key]} ({old.get(key)!r}, now "
                                f"{manifest[key]!r}): leave out --input to use the plan as it is, choose another --output, "
                                "or pass --replan (complete results are kept either way)")
    try:
        os.makedirs(farm_dir(out), exist_ok=True)
        write_atomic(path, _dumps(manifest))
    except OSError as err:
        raise FarmError(f"--output {out}: cannot write there ({err.strerror or err})") from None
    return "new" if old is None else "updated"


def load(out):
    path = manifest_path(os.path.abspath(out))
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except FileNotFoundError:
        raise FarmError(f"{out}: no farm plan there ({path} is missing): run 'farm plan' first") from None
    except (OSError, ValueError) as err:
        raise FarmError(f"{path}: cannot read it ({err})") from None
    if manifest.get("version") != VERSION:
        raise FarmError(f"{path}: version {manifest.get('version')!r}, this farm tool reads {VERSION}")
    return manifest


def stem(name):
    return os.path.splitext(name)[0]


def result_complete(out, name, formats):
    """A photo's result is complete when its folder holds a readable report.json whose files all exist and
    include every requested format. The batch moves a folder into place only when it is whole, so this is
    only false for a missing or a foreign folder (or one made with fewer formats)."""
    folder = os.path.join(out, stem(name))
    try:
        with open(os.path.join(folder, "report.json"), encoding="utf-8") as f:
            report = json.load(f)
        files = report["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if not all(os.path.isfile(os.path.join(folder, f)) for f in files):
        return False
    return all(any(f.lower().endswith("." + fmt) for f in files) for fmt in formats)


def incomplete_chunks(manifest):
    out = manifest["output"]
    return [i for i, names in enumerate(manifest["chunks"])
            if not all(result_complete(out, n, manifest["formats"]) for n in names)]

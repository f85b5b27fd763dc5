"""Writing results without losing anything the user owns (no bpy at module level; the batch and the scene use it).

- ``staging_dir``: where a job writes its files before they go to the user's folder: under Blender's extension
  user folder (``<extensions>/.user/<repo>/<extension>/jobs``), never beside the user's files, and kept there
  when they cannot be moved into place, so a new result is never lost either.
- ``free_path``: the first of ``name.ext``, ``name.001.ext``, … that does not exist (Blender's own numbering), for
  files the user did not name themselves (the texture beside an export, the frames of a preview video).
- ``install_result``: put a staged result into its folder. An earlier result there is moved aside first, the
  new files moved in, and only then is the old one deleted; if any move fails, what was moved is moved back
  and nothing is deleted. Only files an earlier result's report lists as its own are ever moved or deleted:
  anything else in the folder (the user's notes, renders) stays where it is.
"""

import errno
import os
import shutil
import tempfile

from .errors import InputError

JOBS_FOLDER = "jobs"


def staging_dir(package, prefix):
    """A new folder for one job's files under the extension's user folder (Blender's, not the user's)."""
    import bpy

    root = bpy.utils.extension_path_user(package, path=JOBS_FOLDER, create=True)
    return tempfile.mkdtemp(prefix=prefix, dir=root)


def free_path(path):
    """``path`` when nothing is there, else the first free ``stem.NNN.ext`` beside it."""
    if not os.path.lexists(path):
        return path
    stem, ext = os.path.splitext(path)
    for i in range(1, 10000):
        candidate = f"{stem}.{i:03d}{ext}"
        if not os.path.lexists(candidate):
            return candidate
    raise InputError(f"{path} and its numbered variants .001 to .9999 all exist: choose another name.")


def safe_relpath(entry):
    """A report's file entry as a relative path inside its folder, or None when it points elsewhere."""
    if not isinstance(entry, str) or not entry or "\0" in entry:
        return None
    norm = os.path.normpath(entry.replace("\\", "/"))
    if os.path.isabs(norm) or norm.startswith("..") or norm in (".", "") or ":" in norm:
        return None
    return norm


def listed_files(folder, entries, dir_pattern=("frame_", ".png")):
    """The files under ``folder`` that ``entries`` (a report's ``files``) name and that exist: plain files, and
    for an entry that is a folder (reports before files were listed one by one: ``preview_frames``) the files
    in it whose names match ``dir_pattern`` (prefix, suffix) — nothing else inside it."""
    out = []
    for entry in entries or ():
        rel = safe_relpath(entry)
        if rel is None:
            continue
        path = os.path.join(folder, rel)
        if os.path.islink(path):
            continue
        if os.path.isfile(path):
            out.append(rel)
        elif os.path.isdir(path):
            pre, suf = dir_pattern
            out += [os.path.join(rel, n) for n in sorted(os.listdir(path))
                    if n.startswith(pre) and n.endswith(suf) and os.path.isfile(os.path.join(path, n))
                    and not os.path.islink(os.path.join(path, n))]
    return sorted(set(out))


def files_under(folder):
    """Every file below ``folder`` as sorted relative paths ('/' separated)."""
    out = []
    for root, _, names in os.walk(folder):
        for n in names:
            out.append(os.path.relpath(os.path.join(root, n), folder).replace(os.sep, "/"))
    return sorted(out)


def _move(src, dst, made_dirs):
    """Move one file, never over an existing one; across file systems copy then delete the source."""
    if os.path.lexists(dst):
        raise FileExistsError(errno.EEXIST, "already exists", dst)
    parent = os.path.dirname(dst)
    missing = []
    while parent and not os.path.isdir(parent):
        missing.append(parent)
        parent = os.path.dirname(parent)
    for d in reversed(missing):
        os.mkdir(d)
        made_dirs.append(d)
    try:
        os.replace(src, dst)
    except OSError as err:
        if err.errno != errno.EXDEV:
            raise
        shutil.copy2(src, dst)
        os.remove(src)


def _remove_empty_dirs(dirs):
    for d in sorted(set(dirs), key=len, reverse=True):
        try:
            os.rmdir(d)
        except OSError:
            pass


class NotInstalledError(InputError):
    """The new result could not be moved into place; nothing was lost (the message says where each one is)."""


def install_result(staging, final, new_files, old_files, aside_root):
    """Move ``new_files`` (relative paths under ``staging``) into ``final``, replacing ``old_files`` (an earlier
    result's own files there). Old files go aside into a folder under ``aside_root`` first and are deleted only
    once every new file is in; on a failure everything is moved back and ``NotInstalledError`` names where the
    new result is (still in ``staging``). Returns the files of the earlier result that were deleted."""
    made_dirs = []
    if not os.path.isdir(final):
        os.makedirs(final)
        made_dirs.append(final)
    aside = tempfile.mkdtemp(prefix="replaced-", dir=aside_root)
    moved_aside, moved_in, aside_dirs = [], [], []
    try:
        for rel in old_files:
            _move(os.path.join(final, rel), os.path.join(aside, rel), aside_dirs)
            moved_aside.append(rel)
        for rel in new_files:
            _move(os.path.join(staging, rel), os.path.join(final, rel), made_dirs)
            moved_in.append(rel)
    except OSError as err:
        problems = _roll_back(staging, final, aside, moved_in, moved_aside)
        _remove_empty_dirs(made_dirs)
        where = (f"the earlier result in {final} is as it was" if not problems else
                 f"some files could not be put back ({'; '.join(problems)}); the earlier result's files are in "
                 f"{aside}")
        raise NotInstalledError(
            f"The new result could not be moved into {final} ({err.strerror or err}: "
            f"{err.filename or ''}); {where}, and the new result is in {staging}. Close any program that holds "
            "these files and run again.") from None
    shutil.rmtree(aside, ignore_errors=True)  # only the earlier result's own files are in it
    _remove_empty_dirs(os.path.join(final, os.path.dirname(rel)) for rel in old_files if os.path.dirname(rel))
    return list(old_files)


def _roll_back(staging, final, aside, moved_in, moved_aside):
    problems, dirs = [], []
    for rel in reversed(moved_in):
        try:
            _move(os.path.join(final, rel), os.path.join(staging, rel), dirs)
        except OSError as err:
            problems.append(f"{rel}: {err.strerror or err}")
    for rel in reversed(moved_aside):
        try:
            _move(os.path.join(aside, rel), os.path.join(final, rel), dirs)
        except OSError as err:
            problems.append(f"{rel}: {err.strerror or err}")
    if not problems:
        shutil.rmtree(aside, ignore_errors=True)
    return problems

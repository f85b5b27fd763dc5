"""Nothing the user owns is lost, and no result either: the batch replaces an earlier result file by file (a
failed move puts everything back, both results survive), the user's own files in a result folder stay, exports
and preview frames never overwrite files the user did not name, and intermediate files never go into the user's
folders. The batch runs in this process (``batch.process_photo``, as ``run_photos`` calls it) on the learned
stand-in job, so ``os.replace`` can be made to fail the way a Windows file lock makes it fail."""

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import bpy
import pytest

import onnx  # noqa: F401  the stand-in models are written with onnx
from extension_modules import ext_module


def _args(batch_script, job, out, *extra):
    return batch_script.parse_args(["blender", "--", "--input", job.photo, "--output", str(out), "--path", "learned",
                                    "--models-dir", job.models_dir, "--smpl", job.smpl, "--texture", "1024",
                                    "--faces", "2000", *extra])


def _digests(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module", autouse=True)
def private_temp(tmp_path_factory):
    """The system temporary folder, as this process sees it, is a private one here: what is left in it is this
    module's (other processes on the machine share the real one)."""
    folder = tmp_path_factory.mktemp("system-temp")
    saved, tempfile.tempdir = tempfile.tempdir, str(folder)
    yield folder
    tempfile.tempdir = saved


def _temp_entries():
    return set(os.listdir(tempfile.gettempdir()))


@pytest.fixture(scope="module")
def pristine(addon, batch_script, job, tmp_path_factory):
    """One batch result, made once; each test gets its own copy of it (the earlier result it replaces)."""
    out = tmp_path_factory.mktemp("pristine")
    before = _temp_entries()
    scene_job = ext_module(addon, "scene.job")
    real = scene_job.build_and_export
    seen = {}

    def watched(character, out_dir, *a, **kw):  # what the user's folder holds while the files are written
        seen["out_dir"], seen["listing"] = out_dir, sorted(os.listdir(out))
        return real(character, out_dir, *a, **kw)

    scene_job.build_and_export = watched
    try:
        report = batch_script.process_photo(addon, job.photo, _args(batch_script, job, out, "--format", "blend,glb"),
                                            str(out))
    finally:
        scene_job.build_and_export = real
    report["_seen"] = seen
    return out, report, before


@pytest.fixture
def first_result(pristine, tmp_path):
    src, report, before = pristine
    out = tmp_path / "out"
    shutil.copytree(src, out)
    return out, out / "standin", report, before


def test_a_result_holds_only_its_files_and_no_temporary_ones(addon, first_result):
    out, folder, report, before = first_result
    assert sorted(os.listdir(out)) == ["standin"]  # no hidden partial folder beside it
    # nor while it was being written: the files were staged outside the user's folder
    assert report["_seen"]["listing"] == [] and not report["_seen"]["out_dir"].startswith(str(out.parent))
    names = sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())
    report = {k: v for k, v in report.items() if k != "_seen"}
    assert names == report["files"] and not any(n.startswith(".") for n in names)
    assert _temp_entries() <= before  # the preview's renders went to the system temp folder, and were removed
    jobs = bpy.utils.extension_path_user(addon.__name__, path="jobs")
    assert not os.path.isdir(jobs) or os.listdir(jobs) == []  # the staging folder is gone once moved in


def test_a_users_files_survive_a_new_result(addon, batch_script, job, first_result):
    out, folder, report, _ = first_result
    (folder / "notes.txt").write_text("my notes")
    (folder / "renders").mkdir()
    (folder / "renders" / "shot.png").write_bytes(b"mine")
    old_report = (folder / "report.json").read_text()
    new = batch_script.process_photo(addon, job.photo, _args(batch_script, job, out, "--format", "glb"), str(out))
    assert (folder / "notes.txt").read_text() == "my notes" and (folder / "renders" / "shot.png").read_bytes() == b"mine"
    assert (folder / "report.json").read_text() != old_report
    assert not (folder / "standin.blend").exists()  # the earlier result's own file, deleted with it
    assert sorted(new["replaced"]) == sorted(report["files"])  # the report lists what it deleted


def test_a_users_file_in_the_way_is_refused_not_overwritten(addon, batch_script, job, first_result):
    out, folder, _, _ = first_result
    (folder / "standin.fbx").write_bytes(b"my own fbx")
    errors = ext_module(addon, "errors")
    with pytest.raises(errors.InputError, match="standin.fbx is in the way"):
        batch_script.process_photo(addon, job.photo, _args(batch_script, job, out, "--format", "fbx"), str(out))
    assert (folder / "standin.fbx").read_bytes() == b"my own fbx"


def test_a_failed_replace_keeps_both_results(addon, batch_script, job, first_result, monkeypatch):
    """``os.replace`` fails for the new result's files (a file lock): the earlier result stays as it was and the
    new one is kept, where the message says."""
    out, folder, _, _ = first_result
    old = _digests(folder)
    real_replace = os.replace
    final = str(folder)

    def locked(src, dst, *a, **kw):
        inside = os.path.abspath(str(dst)).startswith(final)
        if inside and "replaced-" not in str(src):  # the new result moving in (putting the old one back works)
            raise PermissionError(13, "The process cannot access the file because it is being used", str(dst))
        return real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(os, "replace", locked)
    with pytest.raises(Exception) as info:
        batch_script.process_photo(addon, job.photo, _args(batch_script, job, out, "--format", "glb"), str(out))
    monkeypatch.setattr(os, "replace", real_replace)
    assert _digests(folder) == old  # the earlier result, byte for byte
    message = str(info.value)
    assert "is as it was" in message and "the new result is in " in message
    kept = Path(message.split("the new result is in ")[1].split(". ")[0])
    assert (kept / "standin.glb").stat().st_size > 1000 and json.loads((kept / "report.json").read_text())["files"]


def test_export_never_overwrites_a_texture_beside_it(addon, clean_scene, first_result, tmp_path):
    _, folder, _, _ = first_result
    bpy.ops.wm.open_mainfile(filepath=str(folder / "standin.blend"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = arm
    (tmp_path / "hero_texture.png").write_bytes(b"the user's painted texture")
    assert bpy.ops.charphoto.export_character(filepath=str(tmp_path / "hero.glb")) == {"FINISHED"}
    assert (tmp_path / "hero_texture.png").read_bytes() == b"the user's painted texture"
    assert (tmp_path / "hero_texture.001.png").stat().st_size > 1000 and (tmp_path / "hero.glb").is_file()
    bpy.ops.wm.read_homefile(use_empty=True)


def test_preview_video_keeps_frames_already_there(addon, clean_scene, first_result, tmp_path):
    _, folder, _, _ = first_result
    bpy.ops.wm.open_mainfile(filepath=str(folder / "standin.blend"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = arm
    frames = tmp_path / "clip_frames"
    frames.mkdir()
    (frames / "frame_0001.png").write_bytes(b"a frame the user kept")
    before = _temp_entries()
    assert bpy.ops.charphoto.preview_video(filepath=str(tmp_path / "clip.webp"), video_format="WEBP", resolution=64,
                                           turntable_seconds=0.25, fps=8) == {"FINISHED"}
    assert (frames / "frame_0001.png").read_bytes() == b"a frame the user kept"
    assert sorted(os.listdir(tmp_path / "clip_frames.001")) == ["frame_0001.png", "frame_0002.png"]
    assert not any(n.startswith(".") for n in os.listdir(tmp_path) + os.listdir(tmp_path / "clip_frames.001"))
    assert _temp_entries() <= before
    bpy.ops.wm.read_homefile(use_empty=True)

"""A successful learned job, end to end, as a user runs it: the stand-in models under the registry's file names,
an SMPL file and a cut-out photo, through the headless batch and through the Add operator. The files are read
back by Blender and the self-check is in the report; the photo camera Blender builds sees the character where
the photo shows the person (Blender's own projection, ``world_to_camera_view``, is the oracle)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

import onnx  # noqa: F401  the stand-in models are written with onnx (every dev venv has it)
from extension_modules import ext_module

ROOT = Path(__file__).resolve().parents[2]
CHARPHOTO = ROOT / "tools" / "charphoto"


def _learned_args(job):
    return ["--path", "learned", "--models-dir", job.models_dir, "--smpl", job.smpl, "--texture", "1024",
            "--faces", "4000"]


@pytest.fixture(scope="module")
def batch(job, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    env = dict(os.environ, CHARPHOTO_PYTHON=sys.executable)
    proc = subprocess.run([str(CHARPHOTO), "--input", job.photo, "--output", str(out), "--format", "blend,glb,fbx",
                           *_learned_args(job)], capture_output=True, text=True, env=env, timeout=900)
    return out, proc


def _blender_projection(cam_obj, mesh_obj, size):
    """Photo pixels of the evaluated mesh's vertices through Blender's photo camera (rendering at ``size``),
    and the vertices themselves (world, Blender axes)."""
    from bpy_extras.object_utils import world_to_camera_view

    scene = bpy.context.scene
    h, w = size
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = w, h, 100
    deps = bpy.context.evaluated_depsgraph_get()
    deps.update()
    ev = mesh_obj.evaluated_get(deps)
    M = ev.matrix_world
    world = [M @ v.co for v in ev.data.vertices]
    co = [world_to_camera_view(scene, cam_obj, p) for p in world]
    return np.array([(c.x * w, (1.0 - c.y) * h) for c in co]), np.array([tuple(p) for p in world])


def test_batch_finishes_a_learned_job(batch):
    out, proc = batch
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr and "Internal error" not in proc.stdout
    assert "ok standin.png" in proc.stdout and "quality " in proc.stdout
    folder = out / "standin"
    report = json.loads((folder / "report.json").read_text())
    for name in ("standin.blend", "standin.glb", "standin.fbx", "standin_texture.png", "preview.png"):
        assert name in report["files"] and (folder / name).stat().st_size > 1000, name
    assert report["path"] == "learned" and report["bones"] == 24
    q = report["quality"]
    assert q["verdict"] in ("good", "usable", "poor") and "far_pct" in q["checks"]
    # the photo camera lets the silhouette be checked; the one IoU of the report is the self-check's
    assert q["checks"]["silhouette_iou"]["value"] == report["silhouette_iou"] >= 0.8
    assert "silhouette_iou" not in report["fit"]
    # what could not be checked is named, with its reason
    assert "landmark" in q["skipped"]["landmark_error_pct"] and "learned" in q["skipped"]["fit_reproj_pct"]
    assert "warnings" not in report["fit"]


def test_batch_learned_files_read_back(batch, clean_scene):
    out, _ = batch
    folder = out / "standin"
    bpy.ops.wm.open_mainfile(filepath=str(folder / "standin.blend"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    mesh = next(o for o in arm.children if o.type == "MESH")
    cam = next(o for o in bpy.data.objects if o.type == "CAMERA")
    assert len(arm.data.bones) == 24 and mesh.modifiers[0].object == arm
    assert cam.data.background_images[0].image is not None
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(folder / "standin.glb"))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1 and len(arms[0].data.bones) == 24
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=str(folder / "standin.fbx"))
    assert any(o.type == "ARMATURE" for o in bpy.data.objects)
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture
def learned_prefs(addon, job):
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    saved = prefs.models_dir, prefs.smpl_file
    prefs.models_dir, prefs.smpl_file = job.models_dir, job.smpl
    yield prefs
    prefs.models_dir, prefs.smpl_file = saved


def test_add_operator_adds_a_learned_character(addon, clean_scene, job, learned_prefs):
    assert bpy.ops.charphoto.add_character(filepath=job.photo, path="learned", texture_size="1024",
                                           target_faces=4000) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    assert arm.type == "ARMATURE" and arm["charphoto_path"] == "learned"
    coll = arm.users_collection[0]
    assert sorted(o.type for o in coll.objects) == ["ARMATURE", "CAMERA", "MESH"]
    mesh = next(o for o in coll.objects if o.type == "MESH")
    cam = next(o for o in coll.objects if o.type == "CAMERA")
    # in the photo pose, Blender's photo camera shows the character over the person, as the core's camera
    # (the self-check's projection) does
    build = ext_module(addon, "scene.build")
    build.show_photo_pose(arm, True)
    mask = job.scene.photo.mask
    uv, world = _blender_projection(cam, mesh, mask.shape)
    build.show_photo_pose(arm, False)
    quality = ext_module(addon, "inference.checks.quality")
    core_uv, _ = quality.project(build.from_blender(world - np.array(arm.location)), json.loads(arm["charphoto_camera"]))
    assert np.abs(uv - core_uv).max() < 0.5
    from scipy.ndimage import binary_dilation

    near = binary_dilation(mask, iterations=3)
    rows, cols = np.clip(uv[:, 1].astype(int), 0, mask.shape[0] - 1), np.clip(uv[:, 0].astype(int), 0, mask.shape[1] - 1)
    assert near[rows, cols].mean() > 0.97
    mrows = np.flatnonzero(mask.any(axis=1))
    assert abs(np.ptp(uv[:, 1]) / (mrows[-1] + 1 - mrows[0]) - 1) < 0.1


def test_learned_crop_warning_is_in_the_report_warnings(addon, job, tmp_path):
    """A person wider than PIFu's square crop (1.138 × their height) is cut at its sides: the report's own
    ``warnings`` say so, once, not only the reconstruction's numbers (``report["fit"]``)."""
    from PIL import Image

    rgba = np.array(Image.open(job.photo))
    alpha = rgba[..., 3] > 0
    rows, cols = np.flatnonzero(alpha.any(axis=1)), np.flatnonzero(alpha.any(axis=0))
    height = int(rows[-1] + 1 - rows[0])
    wide = np.pad(rgba, ((0, 0), (height, height), (0, 0)))  # room beside the person
    cx, half, r = height + (cols[0] + cols[-1]) // 2, int(0.7 * height), int(rows[0] + height // 5)
    wide[r:r + max(height // 40, 2), cx - half:cx + half] = (200, 120, 80, 255)  # a pole held across the shoulders
    assert 2 * half > 1.138 * height  # wider than the crop, by the photo's own measure
    photo = tmp_path / "wide.png"
    Image.fromarray(wide, "RGBA").save(photo)
    pipeline = ext_module(addon, "pipeline")
    options = pipeline.Options(texture_size=1024, target_faces=4000, path="learned", models_dir=job.models_dir,
                               smpl_file=job.smpl)
    report = pipeline.run(str(photo), options).report
    crop = [w for w in report["warnings"] if "crop" in w.lower()]
    assert len(crop) == 1 and "cut at the sides" in crop[0], report["warnings"]
    assert "warnings" not in report["fit"]

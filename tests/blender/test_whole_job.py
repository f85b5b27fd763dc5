"""The whole job on the built-in path: the headless batch as a user runs it, its exports loaded back by
independent readers (Blender's glTF importer, trimesh, the glb's own JSON), its handling of bad input, and
the Add operator plus the sidebar operators in the running Blender."""

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[2]
CHARPHOTO = ROOT / "tools" / "charphoto"
REPORT_KEYS = {"path", "seconds", "total_seconds", "vertices", "faces", "bones", "texture_size", "silhouette_iou",
               "warnings", "files"}


def _charphoto(*args, timeout=900):
    env = dict(os.environ, CHARPHOTO_PYTHON=sys.executable)  # this Blender version's bpy
    return subprocess.run([str(CHARPHOTO), *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=timeout)


def _photo(rendered_photos, name):
    return next(item for item in rendered_photos if item["name"] == name)


def _glb_json(path):
    data = Path(path).read_bytes()
    magic, _, _ = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF"
    length, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + length])


@pytest.fixture(scope="module")
def batch_run(rendered_photos, tmp_path_factory):
    """One batch over a folder mixing good and bad photos, as a user would run it."""
    src = tmp_path_factory.mktemp("photos")
    good = _photo(rendered_photos, "a_pose_average")["photo"]
    shutil.copy(good, src / "good.png")
    # two people side by side: the larger is used, with a warning
    a = Image.open(_photo(rendered_photos, "walking_slim_skirt")["photo"]).convert("RGB")
    b = Image.open(good).convert("RGB").resize((int(a.width * 0.8), int(a.height * 0.8)))
    pair = Image.new("RGB", (a.width + b.width, a.height), (150, 160, 175))
    pair.paste(a, (0, 0))
    pair.paste(b, (a.width, a.height - b.height))
    pair.save(src / "pair.png")
    rng = np.random.default_rng(3)
    Image.fromarray((rng.random((512, 512, 3)) * 255).astype(np.uint8)).save(src / "noise.png")
    (src / "corrupt.jpg").write_bytes(b"\xff\xd8\xff\xe0" + os.urandom(300))
    import bvh_writer

    bvh = tmp_path_factory.mktemp("mocap") / "wave.bvh"
    bvh_writer.write_bvh(str(bvh), bvh_writer.make_clip("mixamo", n_frames=10, fps=30.0))
    out = tmp_path_factory.mktemp("out")
    import time

    t0 = time.monotonic()
    proc = _charphoto("--input", src, "--output", out, "--format", "blend,glb,fbx", "--texture", "1024",
                      "--mocap", bvh, "--preview-video")
    proc.wall_seconds = time.monotonic() - t0
    return src, out, proc


def test_batch_exit_code_and_one_line_per_photo(batch_run):
    src, out, proc = batch_run
    assert proc.returncode == 1, proc.stdout + proc.stderr  # some photos failed
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(("ok ", "FAILED "))]
    assert len(lines) == 4, proc.stdout
    by_name = {ln.split()[1]: ln for ln in lines}
    assert by_name["good.png"].startswith("ok ")
    assert by_name["pair.png"].startswith("ok ") and "2 people" in by_name["pair.png"]
    assert by_name["noise.png"].startswith("FAILED ") and "No person" in by_name["noise.png"]
    assert by_name["corrupt.jpg"].startswith("FAILED ") and "corrupt.jpg" in by_name["corrupt.jpg"]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "2 of 4 photo(s) done, 2 failed" in proc.stdout


def test_failed_photos_leave_no_files(batch_run):
    _, out, _ = batch_run
    assert sorted(p.name for p in out.iterdir()) == ["good", "pair"]


def test_report_and_files(batch_run):
    _, out, proc = batch_run
    report = json.loads((out / "good" / "report.json").read_text())
    assert REPORT_KEYS <= set(report)
    assert report["path"] == "builtin" and report["texture_size"] == 1024
    # the timings add up: the total is the stages' sum and fits in the batch's own wall-clock time (measured
    # here, around the whole run of four photos), and the real work took real time
    stages = report["seconds"]
    assert abs(report["total_seconds"] - sum(stages.values())) < 0.01 and all(v >= 0 for v in stages.values())
    assert report["total_seconds"] < proc.wall_seconds and report["seconds"]["Building and exporting"] > 0.05
    assert 0.85 <= report["silhouette_iou"] <= 1.0
    for name in ("good.blend", "good.glb", "good.fbx", "preview.png", "good_texture.png", "report.json"):
        assert name in report["files"] and (out / "good" / name).is_file(), name
    video = next(f for f in report["files"] if f.startswith("preview.") and f != "preview.png")
    assert (out / "good" / video).stat().st_size > 10000  # --preview-video: named in the report, written
    prev = Image.open(out / "good" / "preview.png")
    assert prev.width > 2 * prev.height  # photo | front | back


def test_glb_has_skin_texture_and_bones(batch_run, clean_scene):
    _, out, _ = batch_run
    glb = out / "good" / "good.glb"
    report = json.loads((out / "good" / "report.json").read_text())
    doc = _glb_json(glb)
    assert len(doc["skins"]) == 1 and len(doc["skins"][0]["joints"]) == report["bones"]
    # the --mocap clip from its NLA track, and the photo pose (a one-frame clip) from its muted track
    assert sorted(a["name"] for a in doc["animations"]) == ["Photo Pose", "wave"]
    assert doc["images"] and doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]
    import trimesh

    scene = trimesh.load(str(glb))
    geoms = list(scene.geometry.values())
    assert len(geoms) == 1 and len(geoms[0].faces) == report["faces"]
    assert geoms[0].visual.kind == "texture" and geoms[0].visual.material.baseColorTexture is not None
    # Blender's own importer reads it back with the same bone count and a textured material
    bpy.ops.import_scene.gltf(filepath=str(glb))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.data.objects if o.type == "MESH" and o.users_scene]  # not the bone-shape helper
    meshes = [o for o in meshes if o.find_armature() is not None]
    assert len(arms) == 1 and len(arms[0].data.bones) == report["bones"]
    assert len(meshes) == 1 and meshes[0].find_armature() == arms[0]
    assert len(meshes[0].vertex_groups) > 0
    mat = meshes[0].active_material
    assert any(n.type == "TEX_IMAGE" and n.image is not None for n in mat.node_tree.nodes)


def test_the_batch_exports_deform_like_the_blend(batch_run, clean_scene):
    """The batch's own glb and FBX (the latter through assimp), judged by outside readers against its .blend:
    the validator finds no error, the FBX has the .blend's bones and mocap clip, and both files' own skinning
    at a frame of the clip is Blender's deform within 1 mm (tests/fixtures/export_readers.py)."""
    import gltf_skin
    from export_readers import _deform_ok, assimp_facts, deform_error, fbx_matches_blend, validate

    _, out, _ = batch_run
    assert validate(out / "good" / "good.glb")["issues"]["numErrors"] == 0
    bpy.ops.wm.open_mainfile(filepath=str(out / "good" / "good.blend"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    mesh = next(o for o in arm.children if o.type == "MESH")
    assert fbx_matches_blend(out / "good" / "good.fbx", arm) == []
    fbx, _, clips = assimp_facts(out / "good" / "good.fbx")
    for name, doc in (("glb", gltf_skin.Gltf.load(out / "good" / "good.glb")), ("fbx", fbx)):
        clip = next(a["name"] for a in doc.doc["animations"] if a["name"].split("|")[-1] == "wave")
        r = deform_error(doc, arm, mesh, clip)
        print(f"batch {name}: max |skinned − Blender| {1000 * r['err']:.3f} mm at frame {r['frame']}")
        assert r["moved"] > 0.01 and _deform_ok(r), (name, r)
    bpy.ops.wm.read_homefile(use_empty=True)


def test_blend_holds_the_character(batch_run, clean_scene):
    _, out, _ = batch_run
    bpy.ops.wm.open_mainfile(filepath=str(out / "good" / "good.blend"))
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1
    mesh = next(o for o in arms[0].children if o.type == "MESH")
    assert mesh.modifiers[0].type == "ARMATURE" and mesh.modifiers[0].object == arms[0]
    tex = next(n.image for n in mesh.active_material.node_tree.nodes if n.type == "TEX_IMAGE")
    assert tex.packed_file is not None and tex.size[0] == 1024
    cams = [o for o in bpy.data.objects if o.type == "CAMERA"]
    assert len(cams) == 1 and cams[0].data.background_images[0].image is not None
    tracks = {t.name: t.mute for t in arms[0].animation_data.nla_tracks}
    assert tracks == {"Photo Pose": True, "wave": False} and arms[0].animation_data.action is None
    bpy.ops.wm.read_homefile(use_empty=True)


def _deviation_from_rest(mesh):
    """Largest distance between the evaluated (deformed) mesh and its rest vertices."""
    deps = bpy.context.evaluated_depsgraph_get()
    ev = mesh.evaluated_get(deps)
    me = ev.to_mesh()
    posed = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", posed)
    ev.to_mesh_clear()
    rest = np.empty(len(mesh.data.vertices) * 3)
    mesh.data.vertices.foreach_get("co", rest)
    return float(np.abs(posed - rest).max())


def test_bad_arguments_exit_2(tmp_path, rendered_photos):
    proc = _charphoto("--input", tmp_path / "missing.png", "--output", tmp_path / "o")
    assert proc.returncode == 2 and "no such file or folder" in proc.stdout
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permission bits: use a path under a file instead
            target = tmp_path / "a_file"
            target.write_text("x")
            target = target / "out"
        else:
            target = locked / "out"
        proc = _charphoto("--input", _photo(rendered_photos, "a_pose_average")["photo"], "--output", target)
        assert proc.returncode == 2 and "cannot write there" in proc.stdout, proc.stdout
    finally:
        locked.chmod(0o700)
    proc = _charphoto("--input", tmp_path, "--output", tmp_path / "o", "--format", "obj")
    assert proc.returncode == 2 and "--format" in proc.stdout


def test_learned_path_without_models_fails_clearly(tmp_path, rendered_photos):
    out = tmp_path / "o"
    proc = _charphoto("--input", _photo(rendered_photos, "a_pose_average")["photo"], "--output", out,
                      "--path", "learned", "--models-dir", tmp_path)
    assert proc.returncode == 1
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED"))
    assert "learned path" in line and "not found" in line
    assert "Traceback" not in proc.stdout + proc.stderr
    assert list(out.iterdir()) == []


def test_mismatched_learned_model_is_named(tmp_path, addon, rendered_photos):
    import importlib

    registry = importlib.import_module(addon.__name__ + ".inference.learned.registry")
    models = tmp_path / "models"
    models.mkdir()
    bad = registry.LEARNED_MODELS[0].filename
    (models / bad).write_bytes(b"\x08\x07not really onnx")
    proc = _charphoto("--input", _photo(rendered_photos, "a_pose_average")["photo"], "--output", tmp_path / "o",
                      "--path", "learned", "--models-dir", models)
    assert proc.returncode == 1
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED"))
    assert f"{bad}: not a readable ONNX model" in line, line


def test_output_never_replaces_a_folder_it_did_not_write(tmp_path, rendered_photos):
    photo = tmp_path / "me.png"
    shutil.copy(_photo(rendered_photos, "a_pose_average")["photo"], photo)
    out = tmp_path / "o"
    (out / "me").mkdir(parents=True)
    (out / "me" / "thesis.txt").write_text("precious")
    proc = _charphoto("--input", photo, "--output", out, "--no-preview")
    assert proc.returncode == 1 and "already exists and is not an earlier result" in proc.stdout
    assert (out / "me" / "thesis.txt").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == ["me"]


def test_photos_with_the_same_stem_do_not_overwrite_each_other(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    Image.fromarray(np.zeros((300, 200, 3), np.uint8)).save(src / "a.jpg")
    Image.fromarray(np.zeros((300, 200, 3), np.uint8)).save(src / "a.png")
    proc = _charphoto("--input", src, "--output", tmp_path / "o")
    assert proc.returncode == 1
    assert "FAILED a.png: its output folder 'a' is already used by a.jpg" in proc.stdout


def test_unsupported_format_is_one_clear_line(tmp_path):
    gif = tmp_path / "person.gif"
    Image.fromarray(np.zeros((300, 200, 3), np.uint8)).save(gif)
    proc = _charphoto("--input", gif, "--output", tmp_path / "o")
    assert proc.returncode == 1
    assert "FAILED person.gif" in proc.stdout and "not a supported photo type" in proc.stdout
    assert "Traceback" not in proc.stdout + proc.stderr


# -- the operators in the running Blender ------------------------------------------------------------

@pytest.fixture(scope="module")
def added_character(addon, rendered_photos):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.cursor.location = (1.0, 2.0, 0.0)
    photo = _photo(rendered_photos, "a_pose_average")["photo"]
    assert bpy.ops.charphoto.add_character(filepath=str(photo), texture_size="1024") == {"FINISHED"}
    return photo


def test_add_operator_builds_at_the_cursor_selected_with_photo_camera(added_character):
    arm = bpy.context.view_layer.objects.active
    assert arm.type == "ARMATURE" and arm.select_get()
    assert tuple(arm.location) == pytest.approx((1.0, 2.0, 0.0))
    coll = arm.users_collection[0]
    assert coll.name != "Scene Collection"
    kinds = sorted(o.type for o in coll.objects)
    assert kinds == ["ARMATURE", "CAMERA", "MESH"]
    mesh = next(o for o in coll.objects if o.type == "MESH")
    assert mesh.select_get() and mesh.parent == arm
    assert _deviation_from_rest(mesh) < 1e-5  # in its rest pose, the Photo Pose track muted
    cam = next(o for o in coll.objects if o.type == "CAMERA")
    bg = cam.data.background_images[0]
    assert bg.image.packed_file is not None  # an upright copy travels with the .blend
    assert os.path.samefile(bg.image["charphoto_source"], added_character)


def test_one_undo_removes_the_whole_character(added_character):
    """Everything the Add makes is undoable data: one undo step back restores the file. (Headless, operators
    called from Python push no undo step of their own, so the step is pushed here as the UI would.)"""
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "armatures", "cameras", "collections",
                                                      "materials", "actions", "images")}
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.charphoto.add_character(filepath=str(added_character), texture_size="1024") == {"FINISHED"}
    bpy.ops.ed.undo_push(message="Character from Photo")
    assert len(bpy.data.objects) == before["objects"] + 3
    bpy.ops.ed.undo()
    after = {k: len(getattr(bpy.data, k)) for k in before}
    assert after == before


def test_failed_add_leaves_the_scene_unchanged(added_character, tmp_path):
    before = {k: len(getattr(bpy.data, k)) for k in ("objects", "meshes", "materials", "images", "actions",
                                                      "collections", "cameras", "armatures")}
    rng = np.random.default_rng(1)
    noise = tmp_path / "noise.png"
    Image.fromarray((rng.random((400, 400, 3)) * 255).astype(np.uint8)).save(noise)
    with pytest.raises(RuntimeError, match="No person"):
        bpy.ops.charphoto.add_character(filepath=str(noise))
    after = {k: len(getattr(bpy.data, k)) for k in before}
    assert after == before


def test_sidebar_operators_rebake_mocap_export(added_character, tmp_path):
    import bvh_writer

    arm = bpy.context.view_layer.objects.active
    mesh = next(o for o in arm.children if o.type == "MESH")
    # the exporter evaluates every NLA track, the muted Photo Pose included: the rest pose must survive it
    assert bpy.ops.charphoto.export_character(filepath=str(tmp_path / "rest.glb")) == {"FINISHED"}
    assert _deviation_from_rest(mesh) < 1e-5
    assert bpy.ops.charphoto.rebake(size="2048") == {"FINISHED"}
    img = next(n.image for n in mesh.active_material.node_tree.nodes if n.type == "TEX_IMAGE")
    assert tuple(img.size) == (2048, 2048) and img.packed_file is not None

    clip = bvh_writer.make_clip("cmu", n_frames=12, fps=30.0)
    bvh = tmp_path / "walk.bvh"
    bvh_writer.write_bvh(str(bvh), clip)
    assert bpy.ops.charphoto.apply_mocap(filepath=str(bvh)) == {"FINISHED"}
    assert "walk" in [t.name for t in arm.animation_data.nla_tracks][-1]
    assert arm.animation_data.action is None

    out = tmp_path / "c.glb"
    assert bpy.ops.charphoto.export_character(filepath=str(out), file_format="GLB") == {"FINISHED"}
    doc = _glb_json(out)
    assert len(doc["skins"]) == 1 and len(doc.get("animations", [])) >= 1
    assert (tmp_path / "c_texture.png").is_file()

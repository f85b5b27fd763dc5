"""Rigify controls on request: Blender's bundled Rigify generates the rig, Blender's deform (evaluated mesh) judges
it; the glTF-Validator and assimp read its exports. One generation per module (it takes tens of seconds)."""

import importlib
import json
import time

import bpy
import numpy as np
import pytest

import bvh_writer as W
from export_readers import assimp, validate


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _character(addon):
    anny = _mod(addon, "rigging.body.anny")
    unpose = _mod(addon, "rigging.unpose")
    model = anny.load_anny()
    shape = model.zero_shape()
    posed = model.forward(shape, unpose.rest_pose_rotations(model, shape, "A"))
    idx, w = _mod(addon, "rigging.weights").prune(model.weights)
    J = model.n_joints
    ch = _mod(addon, "rigging.character").Character(
        name="Rigified", rest_verts=posed.verts, faces=np.asarray(model.faces, np.int32),
        joint_names=list(model.joint_names), parents=np.asarray(model.parents), rest_joints=posed.joints,
        skin_indices=idx, skin_weights=w, photo_pose=np.tile(np.eye(3), (J, 1, 1)), photo_translation=np.zeros(3),
        metadata={"body_model": "anny"})
    return _mod(addon, "rigging.face").add_face(ch)[0].validate()


@pytest.fixture(scope="module")
def built(addon, tmp_path_factory):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    ch = _character(addon)
    folder = tmp_path_factory.mktemp("clips")
    clip = W.make_clip("cmu", pose="T", n_frames=9, fps=30.0, seed=5)
    W.write_bvh(folder / "walk.bvh", clip)
    assemble = _mod(addon, "scene.assemble")
    t0 = time.perf_counter()
    objs, notes = assemble.add_character_to_scene(ch, bpy.context, rig="rigify", mocap=[folder / "walk.bvh"])
    print(f"Rigify character built in {time.perf_counter() - t0:.1f} s; notes: {notes}")
    return ch, objs, folder / "walk.bvh"


def _verts(addon, mesh):
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    return _mod(addon, "scene.build").evaluated_vertices(mesh, dg)


def _rows(ch, bones):
    """Vertices whose largest weight is on one of ``bones``."""
    top = np.asarray(ch.skin_indices)[:, 0]
    return np.isin(top, [ch.joint_names.index(b) for b in bones])


def test_the_generated_rig_has_ik_and_fk_limbs_and_deforms_the_mesh(addon, built):
    ch, objs, _ = built
    rig = objs.control_rig
    bones = rig.data.bones
    for side in "LR":
        for name in ("hand_ik", "upper_arm_fk", "forearm_fk", "foot_ik", "thigh_fk", "shin_fk", "foot_heel_ik"):
            assert f"{name}.{side}" in bones, name
    assert objs.mesh.modifiers["Armature"].object is rig
    assert {"DEF-upper_arm.L", "DEF-thigh.R", "DEF-f_index.01.L", "DEF-jaw"} <= set(objs.mesh.vertex_groups.keys())
    bpy.context.scene.frame_set(0)  # before the clip: the deform rig at rest
    assert np.abs(_verts(addon, objs.mesh) - _mod(addon, "scene.axes").to_blender(ch.rest_verts)).max() < 1e-4


def _displacement(addon, objs, ik_fk, bone, attr, value):
    """Each vertex's displacement at frame 0 with the left arm switched to IK (0) or FK (1) and one control's
    ``attr`` set to ``value``; the control and the switch are put back."""
    rig = objs.control_rig
    bpy.context.scene.frame_set(0)
    rest = _verts(addon, objs.mesh)
    switch, pb = rig.pose.bones["upper_arm_parent.L"], rig.pose.bones[bone]
    pb.rotation_mode = "XYZ"
    old, old_switch = tuple(getattr(pb, attr)), switch["IK_FK"]
    switch["IK_FK"] = ik_fk
    setattr(pb, attr, value)
    try:
        return np.linalg.norm(_verts(addon, objs.mesh) - rest, axis=1)
    finally:
        setattr(pb, attr, old)
        switch["IK_FK"] = old_switch


def test_moving_the_ik_hand_moves_the_hand_and_not_the_feet(addon, built):
    ch, objs, _ = built
    moved = _displacement(addon, objs, 0.0, "hand_ik.L", "location", (0.0, 0.1, 0.0))
    hand = _rows(ch, ["wrist.L"])
    feet = _rows(ch, ["foot.L", "foot.R"] + [n for n in ch.joint_names if n.startswith("toe")])
    print(f"IK hand moved 10 cm: hand vertices move {np.median(moved[hand]) * 100:.1f} cm (median), "
          f"feet {moved[feet].max() * 1000:.4f} mm (max)")
    assert np.median(moved[hand]) > 0.05 and moved[feet].max() < 1e-5


def test_fk_controls_move_the_forearm(addon, built):
    ch, objs, _ = built
    moved = _displacement(addon, objs, 1.0, "forearm_fk.L", "rotation_euler", (np.radians(40.0), 0.0, 0.0))
    print(f"FK forearm 40 degrees: hand vertices move {np.median(moved[_rows(ch, ['wrist.L'])]) * 100:.1f} cm")
    assert np.median(moved[_rows(ch, ["wrist.L"])]) > 0.05
    assert moved[_rows(ch, ["upperarm01.R", "wrist.R"])].max() < 1e-5


def test_mocap_on_the_control_rig_deforms_like_the_plain_rig(addon, built):
    ch, objs, bvh = built
    scene = bpy.context.scene
    frame = objs.armature.animation_data.nla_tracks[-1].strips[0].frame_start + 4
    scene.frame_set(int(frame))
    controlled = _verts(addon, objs.mesh)
    with _mod(addon, "scene.rigify").deforming_with(objs.mesh, objs.armature):
        scene.frame_set(int(frame))
        plain = _verts(addon, objs.mesh)
    rest = _mod(addon, "scene.axes").to_blender(ch.rest_verts)
    err = np.linalg.norm(controlled - plain, axis=1)
    print(f"mocap frame {frame}: vertices moved up to {np.linalg.norm(plain - rest, axis=1).max() * 100:.1f} cm; "
          f"control rig vs plain rig: max {err.max() * 1000:.2f} mm, median {np.median(err) * 1000:.3f} mm")
    worst = np.argsort(err)[-200:]
    print("worst vertices' bones:", sorted({ch.joint_names[j] for j in np.asarray(ch.skin_indices)[worst, 0]}))
    assert np.linalg.norm(plain - rest, axis=1).max() > 0.05
    assert err.max() < 0.01


def test_rigify_character_exports_pass_the_readers(addon, built, tmp_path):
    ch, objs, _ = built
    export = _mod(addon, "scene.export")
    glb = export.export_character(bpy.context, objs, str(tmp_path / "rigified.glb"))[0]
    issues = validate(glb)["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, json.dumps(issues["messages"][:5])
    fbx = export.export_character(bpy.context, objs, str(tmp_path / "rigified.fbx"), file_format="FBX")[0]
    out = assimp("info", fbx)
    assert "Bones" in out or "bones" in out
    assert objs.mesh.modifiers["Armature"].object is objs.control_rig  # put back after the export


def test_batch_rig_rigify_builds_a_rigify_character(addon, built, tmp_path):
    """``--rig rigify`` reaches the scene build (last in the module: it replaces the scene)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("charphoto_batch_rigify", Path(__file__).parents[2] / "batch.py")
    batch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(batch)
    base = ["blender", "--", "--input", str(tmp_path), "--output", str(tmp_path)]
    assert batch.parse_args(base).rig == "plain"
    args = batch.parse_args(base + ["--rig", "rigify"])
    ch = built[0]
    files, notes = _mod(addon, "scene.job").build_and_export(ch, str(tmp_path), ["glb"], preview_picture=False,
                                                             rig=args.rig)
    rigs = [ob for ob in bpy.data.objects if "charphoto_deform_rig" in ob]
    assert len(rigs) == 1 and "hand_ik.L" in rigs[0].data.bones
    mesh = next(ob for ob in bpy.data.objects if ob.type == "MESH" and "Armature" in ob.modifiers)
    assert mesh.modifiers["Armature"].object is rigs[0]
    assert validate(tmp_path / f"{ch.name}.glb")["issues"]["numWarnings"] == 0


def test_the_headless_batch_with_rig_rigify_builds_and_exits(rendered_photos, tmp_path):
    """The whole batch on a photo, as a user runs it (tools/charphoto, the bpy module): it builds the Rigify
    character and the process exits. bpy 4.5 deadlocked at exit after a Rigify generation; batch.py leaves
    without C++ static destructors under the module."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    item = next(i for i in rendered_photos if i["name"] == "a_pose_average")
    env = dict(os.environ, CHARPHOTO_PYTHON=sys.executable)
    proc = subprocess.run([str(root / "tools" / "charphoto"), "--input", item["photo"], "--output", tmp_path / "out",
                           "--format", "glb", "--texture", "1024", "--faces", "8000", "--no-preview", "--rig",
                           "rigify"], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    stem = Path(item["photo"]).stem
    assert (tmp_path / "out" / stem / f"{stem}.glb").is_file()
    report = json.loads((tmp_path / "out" / stem / "report.json").read_text())
    assert validate(tmp_path / "out" / stem / f"{stem}.glb")["issues"]["numWarnings"] == 0
    assert report["bones"] > 0

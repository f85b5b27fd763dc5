"""A face that can talk and blink: Blender's own deform (shape keys and the Armature modifier, evaluated mesh)
is the oracle for what the face shapes and the jaw bone do; the glTF-Validator and assimp read the exports.

Characters: the Anny body itself in its A-pose rest (its topology: the asset's landmarks are its vertices), and
a decimated child-shaped one (another topology and head size: the shapes reach it through the body
correspondence; it is judged by rays at the eye and the mouth, which need no landmarks).
"""

import importlib
import json
import struct

import bpy
import numpy as np
import pytest
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from export_readers import assimp, validate


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


def _rest_character(addon, phen, name):
    anny = _mod(addon, "rigging.body.anny")
    unpose = _mod(addon, "rigging.unpose")
    prune = _mod(addon, "rigging.weights").prune
    Character = _mod(addon, "rigging.character").Character
    model = anny.load_anny()
    shape = model.phenotype_vector(**phen)
    R = unpose.rest_pose_rotations(model, shape, "A")
    posed = model.forward(shape, R)
    idx, w = prune(model.weights)
    J = model.n_joints
    return Character(name=name, rest_verts=posed.verts, faces=np.asarray(model.faces, np.int32),
                     joint_names=list(model.joint_names), parents=np.asarray(model.parents),
                     rest_joints=posed.joints, skin_indices=idx, skin_weights=w,
                     photo_pose=np.tile(np.eye(3), (J, 1, 1)), photo_translation=np.zeros(3),
                     metadata={"body_model": "anny", "shape": phen}).validate()


@pytest.fixture(scope="module")
def face_character(addon):
    ch, warnings = _mod(addon, "rigging.face").add_face(_rest_character(addon, {}, "Face"))
    assert warnings == []
    return ch.validate()


@pytest.fixture(scope="module")
def child_character(addon):
    decimate = _mod(addon, "texturing.decimate")
    ch = _rest_character(addon, {"age": 0.2, "height": 0.3}, "Child")
    ch = decimate.decimate_character(ch, 12000)
    out, _ = _mod(addon, "rigging.face").add_face(ch)
    return out.validate()


def _landmarks(addon):
    return _mod(addon, "rigging.body.face_shapes").load_face_shapes().landmarks


def _built(addon, ch):
    return _mod(addon, "scene.build").build_character(ch, bpy.context)


def _evaluated(addon, mesh, values=None):
    for kb in mesh.data.shape_keys.key_blocks[1:]:
        kb.value = (values or {}).get(kb.name, 0.0)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    return _mod(addon, "scene.build").evaluated_vertices(mesh, dg)


def _gap(v, a, b):
    return float(np.linalg.norm(v[a] - v[b]))


def test_jaw_open_opens_the_mouth_and_weight_zero_leaves_it(addon, clean_scene, face_character):
    arm, mesh = _built(addon, face_character)
    lm = _landmarks(addon)
    rest = _evaluated(addon, mesh)
    closed = _gap(rest, lm["lip_upper"], lm["lip_lower"])
    opened = _evaluated(addon, mesh, {"jawOpen": 1.0})
    zero = _evaluated(addon, mesh, {"jawOpen": 0.0})
    opening = _gap(opened, lm["lip_upper"], lm["lip_lower"]) - closed
    print(f"jawOpen: lips part by {opening * 1000:.1f} mm at 1; "
          f"{(_gap(zero, lm['lip_upper'], lm['lip_lower']) - closed) * 1000:.3f} mm at 0")
    assert opening >= 0.02
    assert abs(_gap(zero, lm["lip_upper"], lm["lip_lower"]) - closed) < 0.001
    assert np.abs(zero - rest).max() < 1e-6


def _eye_ray(ch, side):
    """A ray from 5 cm in front of the eye joint straight back at it (Blender axes)."""
    to_blender = lambda p: np.array([p[0], -p[2], p[1]])
    eye = to_blender(ch.rest_joints[ch.joint_names.index(f"eye.{side}")])
    return eye + np.array([0.0, -0.05, 0.0]), eye


def _hits_eyeball(ch, mesh, side, values):
    """Whether the ray at the eye first meets the eyeball (its faces' vertices weigh most on the eye bone)."""
    for kb in mesh.data.shape_keys.key_blocks[1:]:
        kb.value = values.get(kb.name, 0.0)
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    tree = BVHTree.FromObject(mesh, dg)
    origin, target = _eye_ray(ch, side)
    _, _, face, _ = tree.ray_cast(Vector(origin), Vector(target - origin))
    assert face is not None
    ev = mesh.evaluated_get(dg)
    me = ev.to_mesh()
    corners = [me.loops[i].vertex_index for i in me.polygons[face].loop_indices]
    ev.to_mesh_clear()
    eye = ch.joint_names.index(f"eye.{side}")
    top = ch.skin_indices[corners, 0]
    return bool(np.all(top == eye))


@pytest.mark.parametrize("side,other,key", [("L", "R", "eyeBlinkLeft"), ("R", "L", "eyeBlinkRight")])
def test_blink_closes_one_eye_and_leaves_the_other(addon, clean_scene, face_character, side, other, key):
    ch = face_character
    arm, mesh = _built(addon, ch)
    lm = _landmarks(addon)
    rest = _evaluated(addon, mesh)
    shut = _evaluated(addon, mesh, {key: 1.0})
    lid = _gap(shut, lm[f"lid_upper_{side}"], lm[f"lid_lower_{side}"])
    print(f"{key}: lids {_gap(rest, lm[f'lid_upper_{side}'], lm[f'lid_lower_{side}']) * 1000:.1f} mm apart at rest, "
          f"{lid * 1000:.3f} mm shut")
    assert lid < 0.001
    assert _gap(shut, lm[f"lid_upper_{other}"], lm[f"lid_lower_{other}"]) == pytest.approx(
        _gap(rest, lm[f"lid_upper_{other}"], lm[f"lid_lower_{other}"]), abs=1e-6)
    moved = np.linalg.norm(shut - rest, axis=1) > 1e-6
    sign = 1.0 if side == "L" else -1.0
    assert np.all(sign * rest[moved, 0] > 0)  # only the blinking side moves (the character's left is +X)
    assert _hits_eyeball(ch, mesh, side, {}) and not _hits_eyeball(ch, mesh, side, {key: 1.0})
    assert _hits_eyeball(ch, mesh, other, {key: 1.0})


def _neck_z(ch):
    return ch.rest_joints[ch.joint_names.index("neck01")][1]  # body Y up = Blender Z


@pytest.mark.parametrize("which", ["face_character", "child_character"])
def test_no_shape_key_moves_anything_below_the_neck(addon, clean_scene, which, request):
    ch = request.getfixturevalue(which)
    arm, mesh = _built(addon, ch)
    names = [kb.name for kb in mesh.data.shape_keys.key_blocks[1:]]
    shapes = _mod(addon, "rigging.body.face_shapes")
    assert names == list(shapes.SHAPE_NAMES) and len(names) == 18
    rest = _evaluated(addon, mesh)
    below = rest[:, 2] < _neck_z(ch)
    worst = {}
    for n in names:
        v = _evaluated(addon, mesh, {n: 1.0})
        worst[n] = float(np.linalg.norm(v - rest, axis=1)[below].max())
    print(which, "largest move below the neck (m):", max(worst.values()))
    assert max(worst.values()) < 1e-6, worst


def test_the_shapes_reach_another_topology_and_head_size(addon, clean_scene, child_character):
    ch = child_character
    arm, mesh = _built(addon, ch)
    assert ch.metadata["face"]["head_scale"] < 0.97  # a child's head: the offsets were scaled down
    rest = _evaluated(addon, mesh)
    opened = _evaluated(addon, mesh, {"jawOpen": 1.0})
    assert np.linalg.norm(opened - rest, axis=1).max() > 0.015
    for side, key in (("L", "eyeBlinkLeft"), ("R", "eyeBlinkRight")):
        assert _hits_eyeball(ch, mesh, side, {}) and not _hits_eyeball(ch, mesh, side, {key: 1.0})


def test_the_jaw_bone_moves_the_lower_face_only(addon, clean_scene, face_character):
    ch = face_character
    arm, mesh = _built(addon, ch)
    lm = _landmarks(addon)
    assert arm.data.bones["jaw"].parent.name == "head" and "jaw" in mesh.vertex_groups
    rest = _evaluated(addon, mesh)
    pb = arm.pose.bones["jaw"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (np.radians(15.0), 0.0, 0.0)  # the bone's local X is the head's lateral axis
    try:
        posed = _evaluated(addon, mesh)
    finally:
        pb.rotation_euler = (0.0, 0.0, 0.0)
    opening = _gap(posed, lm["lip_upper"], lm["lip_lower"]) - _gap(rest, lm["lip_upper"], lm["lip_lower"])
    move = np.linalg.norm(posed - rest, axis=1)
    print(f"jaw bone at 15 degrees: lips part by {opening * 1000:.1f} mm")
    assert opening > 0.01
    assert move[rest[:, 2] < _neck_z(ch)].max() < 1e-6
    assert move[lm["lid_upper_L"]] < 1e-6 and move[lm["lip_upper"]] < 0.002


def _glb_json(path):
    with open(path, "rb") as f:
        data = f.read()
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n])


def test_glb_and_fbx_carry_the_shapes(addon, clean_scene, face_character, tmp_path):
    export = _mod(addon, "scene.export")
    assemble = _mod(addon, "scene.assemble")
    objs, _ = assemble.add_character_to_scene(face_character, bpy.context)
    names = list(_mod(addon, "rigging.body.face_shapes").SHAPE_NAMES)
    glb = export.export_character(bpy.context, objs, str(tmp_path / "face.glb"))[0]
    report = validate(glb)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, json.dumps(issues["messages"][:5])
    doc = _glb_json(glb)
    mesh = doc["meshes"][0]
    assert mesh["extras"]["targetNames"] == names
    assert all(len(p["targets"]) == len(names) for p in mesh["primitives"])
    assert _assimp_morph_counts(glb, tmp_path) == [len(names)]
    fbx = export.export_character(bpy.context, objs, str(tmp_path / "face.fbx"), file_format="FBX")[0]
    assert _assimp_morph_counts(fbx, tmp_path) == [len(names)]
    # assimp's writers drop the names; the FBX holds them as its blend shape channels' names
    data = open(fbx, "rb").read()
    assert all(n.encode() in data for n in names)


def _assimp_morph_counts(path, tmp_path):
    """How many morph targets assimp reads on each primitive of ``path`` (through its own glb export)."""
    out = tmp_path / (path.rsplit("/", 1)[-1] + ".assimp.glb")
    assimp("export", path, out, "-fglb2")
    doc = _glb_json(out)
    return [len(p.get("targets", [])) for m in doc.get("meshes", []) for p in m["primitives"]]

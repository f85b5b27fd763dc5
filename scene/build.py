"""The one module that turns a ``Character`` into Blender data: armature, skinned mesh, material, action.

Axes: the core works in the body model's frame (Y up, facing +Z); Blender is Z up, facing −Y. The one
conversion, (x, y, z) → (x, −z, y), is ``scene/axes.py``'s ``BLENDER_FROM_BODY`` (C below).

Pose conversion: a core local rotation Q_j (rest-pose axes, about the joint) becomes the pose bone's
``rotation_quaternion`` L_j = R_jᵀ · (C Q_j Cᵀ) · R_j, where R_j is the bone's rest orientation in armature
space (``bone.matrix_local``); the root translation t becomes the root bone's ``location`` R_0ᵀ · C t.
With that, Blender's Armature modifier deforms the mesh exactly as ``skinning.lbs_sparse`` does.

The "Photo Pose" action (slotted-action API only) is stored on a *muted* NLA track named "Photo Pose"
(and kept with a fake user): the armature has no active action, so nothing overrides the NLA that mocap
adds; unmute (or solo) the track to see the character as it stood in the photo.
"""

import json

import bpy
import numpy as np
from mathutils import Matrix

from ..rigging.character import default_tails
from ..geometry.rotations import mat_to_quat
from . import material, shape_keys
from .selection import CHARACTER_PROP
from .axes import (BLENDER_FROM_BODY as C, from_blender, pose_bone_path, rest_orientations, rotations_from_blender, rotations_to_blender, to_blender)

PHOTO_POSE = "Photo Pose"
_WEIGHT_BITS = 22  # vertex weights are written as sums of powers of two: exact to 2**-22


def _unique_name(collection, name):
    if name not in collection:
        return name
    i = 1
    while f"{name}.{i:03d}" in collection:
        i += 1
    return f"{name}.{i:03d}"


# --- armature ---------------------------------------------------------------------------------------

def _build_armature(character, context, collection, name):
    arm_data = bpy.data.armatures.new(name)
    arm_obj = bpy.data.objects.new(name, arm_data)
    collection.objects.link(arm_obj)
    heads = to_blender(character.rest_joints)
    tails_src = character.joint_tails if character.joint_tails is not None else default_tails(
        character.rest_joints, character.parents)
    tails = to_blender(tails_src)
    forward, up = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])

    view_layer = context.view_layer
    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm_obj
    arm_obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        ebones = []
        for j, bname in enumerate(character.joint_names):  # a loop over bones, not vertices
            eb = arm_data.edit_bones.new(bname)
            head, tail = heads[j], tails[j]
            if np.linalg.norm(tail - head) < 1e-3:  # Blender drops zero-length bones
                tail = head + np.array([0.0, 0.0, 0.01])
            eb.head, eb.tail = head.tolist(), tail.tolist()
            axis = (tail - head) / np.linalg.norm(tail - head)
            # consistent rolls: each bone's local Z points forward (−Y), or up for bones along ±Y (feet)
            eb.align_roll((up if abs(axis @ forward) > 0.9 else forward).tolist())
            eb.use_deform = True
            if character.parents[j] >= 0:
                eb.parent = ebones[character.parents[j]]
                eb.use_connect = False
            ebones.append(eb)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    for pb in arm_obj.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return arm_obj


def local_to_blender(rotmats, translation, rest_R):
    """Core local rotations (J×3×3) and root translation → pose-bone quaternions (J×4 wxyz) and root location."""
    Qb = rotations_to_blender(rotmats)
    L = np.einsum("jba,jbc,jcd->jad", rest_R, Qb, rest_R)
    quats = mat_to_quat(L)
    t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
    loc = rest_R[0].T @ (C @ t)
    return quats, loc


def pose_armature(arm_obj, joint_names, rotmats, translation=None):
    """Put the armature into a pose given as core local rotations (rest-relative, body frame)."""
    quats, loc = local_to_blender(rotmats, translation, rest_orientations(arm_obj, joint_names))
    pbones = arm_obj.pose.bones
    for j, name in enumerate(joint_names):
        pb = pbones[name]
        pb.rotation_mode = "QUATERNION"
        pb.rotation_quaternion = quats[j].tolist()
        pb.location = loc.tolist() if j == 0 else (0.0, 0.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)


def scene_pose_to_numpy(arm_obj, joint_names):
    """The armature's current pose (``matrix_basis`` of each pose bone) as core local rotations and root
    translation (body frame). Non-root bone locations and scales are not part of the core's model."""
    rest_R = rest_orientations(arm_obj, joint_names)
    pbones = arm_obj.pose.bones
    basis = np.array([np.array(pbones[n].matrix_basis) for n in joint_names])
    L = basis[:, :3, :3]
    Qb = np.einsum("jab,jbc,jdc->jad", rest_R, L, rest_R)
    Q = rotations_from_blender(Qb)
    t = C.T @ (rest_R[0] @ basis[0, :3, 3])
    return Q, t


# --- mesh ---------------------------------------------------------------------------------------------

def _build_mesh(character, name):
    me = bpy.data.meshes.new(name)
    verts = to_blender(character.rest_verts).astype(np.float32)
    faces = np.asarray(character.faces, dtype=np.int32)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.ravel())
    me.loops.add(faces.size)
    me.loops.foreach_set("vertex_index", faces.ravel())
    me.polygons.add(len(faces))
    me.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    me.update(calc_edges=True)
    if hasattr(me, "shade_smooth"):
        me.shade_smooth()
    if character.loop_uvs is not None:
        uv = me.uv_layers.new(name=material.UV_MAP_NAME)
        uv.data.foreach_set("uv", np.asarray(character.loop_uvs, dtype=np.float32).ravel())
    if character.vertex_colors is not None:
        attr = me.color_attributes.new(name="Col", type="FLOAT_COLOR", domain="POINT")
        rgba = np.concatenate([np.asarray(character.vertex_colors, np.float32),
                               np.ones((len(verts), 1), np.float32)], axis=1)
        attr.data.foreach_set("color_srgb", rgba.ravel())
    return me


def _fill_vertex_groups(mesh_obj, character):
    """One group per bone; weights written per bone with a few ``add`` calls on index arrays.

    ``VertexGroup.add`` takes one weight per call, so each weight w is split into its binary digits:
    membership first (weight 0), then one 'ADD' of 2^-b for the vertices whose digit b is set. Float32
    sums of distinct powers of two are exact, so the stored weight is w rounded to 2^-22.
    """
    idx = np.asarray(character.skin_indices)
    w = np.asarray(character.skin_weights, dtype=np.float64)
    scale = 1 << _WEIGHT_BITS
    q = np.rint(w * scale).astype(np.int64)
    groups = [mesh_obj.vertex_groups.new(name=n) for n in character.joint_names]
    rows = np.broadcast_to(np.arange(len(idx))[:, None], idx.shape)
    sel = q > 0
    order = np.argsort(idx[sel], kind="stable")
    bone_of = idx[sel][order]
    vert_of = rows[sel][order]
    q_of = q[sel][order]
    bounds = np.searchsorted(bone_of, np.arange(len(groups) + 1))
    for j, group in enumerate(groups):
        lo, hi = bounds[j], bounds[j + 1]
        if lo == hi:
            continue
        verts, qs = vert_of[lo:hi], q_of[lo:hi]
        group.add(verts.tolist(), 0.0, "REPLACE")
        for b in range(_WEIGHT_BITS + 1):
            hit = (qs >> b) & 1 == 1
            if hit.any():
                group.add(verts[hit].tolist(), float(2.0 ** (b - _WEIGHT_BITS)), "ADD")


def _material(character, name):
    """The character's material (``scene/material.py``): the packed texture through the UV map, else the
    vertex colours, else a plain Principled BSDF."""
    image = material.image_from_array(f"{name} Texture", character.texture) if character.texture is not None else None
    layer = "Col" if character.vertex_colors is not None else None
    return material.build_material(name, image=image, uv_map=material.UV_MAP_NAME, vertex_color_layer=layer)


# --- the photo pose action ------------------------------------------------------------------------

def _photo_pose_action(arm_obj, character, name):
    quats, loc = local_to_blender(character.photo_pose, character.photo_translation,
                                  rest_orientations(arm_obj, character.joint_names))
    action = bpy.data.actions.new(name)
    action.use_fake_user = True
    slot = action.slots.new(id_type="OBJECT", name=arm_obj.name)
    layer = action.layers.new("Layer")
    strip = layer.strips.new(type="KEYFRAME")
    bag = strip.channelbag(slot, ensure=True)
    frame = 1.0

    def key(path, values, group):
        for i, value in enumerate(values):
            fc = bag.fcurves.new(path, index=i)
            fc.group = group
            fc.keyframe_points.add(1)
            fc.keyframe_points.foreach_set("co", [frame, float(value)])
            fc.keyframe_points[0].interpolation = "CONSTANT"
            fc.update()

    for j, bname in enumerate(character.joint_names):
        group = bag.groups.new(bname)
        path = pose_bone_path(bname)  # escaped: a quote or backslash in a bone name stays a valid path
        key(f"{path}.rotation_quaternion", quats[j], group)
        if j == 0:
            key(f"{path}.location", loc, group)

    ad = arm_obj.animation_data_create()
    track = ad.nla_tracks.new()
    track.name = PHOTO_POSE
    nla = track.strips.new(PHOTO_POSE, int(frame), action)
    if nla.action_slot != slot:
        nla.action_slot = slot
    track.mute = True
    ad.action = None
    return action, track


def _set_props(idb, character):
    meta = dict(character.metadata or {})
    idb["charphoto_metadata"] = json.dumps(meta, default=str, sort_keys=True)
    for k, v in meta.items():
        if isinstance(v, (str, int, float, bool)):
            idb[f"charphoto_{k}"] = v
    if character.camera is not None:
        idb["charphoto_camera"] = json.dumps(character.camera, default=lambda o: np.asarray(o).tolist())


# --- entry point ------------------------------------------------------------------------------------

def build_character(character, context, collection_name=None):
    """Create the character in its own collection: (armature object, mesh object)."""
    character.validate()
    name = character.name or "Character"
    coll = bpy.data.collections.new(_unique_name(bpy.data.collections, collection_name or name))
    context.scene.collection.children.link(coll)

    arm_obj = _build_armature(character, context, coll, _unique_name(bpy.data.objects, name))
    mesh = _build_mesh(character, f"{name} Mesh")
    mesh_obj = bpy.data.objects.new(_unique_name(bpy.data.objects, f"{name} Mesh"), mesh)
    coll.objects.link(mesh_obj)
    mesh_obj.parent = arm_obj
    mesh_obj.matrix_parent_inverse = Matrix.Identity(4)
    _fill_vertex_groups(mesh_obj, character)
    shape_keys.add_shape_keys(mesh_obj, character)
    mod = mesh_obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    mesh.materials.append(_material(character, f"{name} Material"))

    for idb in (arm_obj, mesh_obj):
        _set_props(idb, character)
    arm_obj[CHARACTER_PROP] = json.dumps(list(character.joint_names))
    if character.photo_pose is not None:
        _photo_pose_action(arm_obj, character, f"{name} {PHOTO_POSE}")
        reset_pose(arm_obj)
    context.view_layer.objects.active = arm_obj
    return arm_obj, mesh_obj


def reset_pose(arm_obj):
    """Put every pose bone back to its rest transform.

    A muted NLA track no longer drives the bones, but whatever it last wrote stays in the pose bones'
    channels: without this the "rest" character keeps the photo pose in the file and in exports.
    """
    for pb in arm_obj.pose.bones:  # tens of bones, not vertices
        pb.location = (0.0, 0.0, 0.0)
        pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        pb.rotation_euler = (0.0, 0.0, 0.0)
        pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
        pb.scale = (1.0, 1.0, 1.0)


def show_photo_pose(arm_obj, on=True):
    """Unmute (or mute) the "Photo Pose" NLA track of a built character (muting returns it to rest)."""
    ad = arm_obj.animation_data
    track = ad.nla_tracks.get(PHOTO_POSE) if ad else None
    if track is None:
        return False
    track.mute = not on
    if not on:
        reset_pose(arm_obj)
    # NlaTrack.mute's RNA update does not rebuild the depsgraph relations, and with the track muted when
    # they were built the pose is then not re-evaluated after the animation (seen as a stale, random
    # result). Re-assigning the (empty) active action runs AnimData's dependency update, which does.
    ad.action = None
    return True


def evaluated_vertices(obj, depsgraph):
    """World-space evaluated vertex positions (V×3, Blender axes) of a mesh object."""
    ev = obj.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        co = np.empty(len(me.vertices) * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3).astype(np.float64)
        M = np.array(ev.matrix_world)
        return co @ M[:3, :3].T + M[:3, 3]
    finally:
        ev.to_mesh_clear()


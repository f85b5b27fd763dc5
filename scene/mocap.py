"""Mocap in Blender: BVH clips retargeted onto a character's armature, one NLA track and strip per clip.

Each clip becomes its own action (keyed from frame 1) with one slot for the armature object (slotted-action
API only: ``Action.fcurves`` is gone in Blender 5.0), keyed on every pose bone in quaternion mode, and is
placed as a strip on its own NLA track named after the file. Strips are laid one after another (each starts
on the frame after the previous one ends, after any mocap already on the armature) and the scene's frame
range is widened to cover them; ``stack=True`` puts them all at the scene's first frame instead, for
blending in the NLA editor. No active action is left on the armature (it would override the NLA); an action
that was active is kept in the file with a fake user, and the "Photo Pose" track stays muted.

The retargeting itself is bpy-free (``rigging/motion/bvh.py``, ``rigging/motion/retarget.py``). Here the armature's
rest skeleton is read back into the body frame (Blender Z-up → Y-up, the inverse of ``scene/build.py``'s
``(x, y, z) → (x, -z, y)``) and the resulting rotations are turned into each bone's own rest frame.
"""

import json
import os

import bpy
import numpy as np

from ..errors import InputError
from ..rigging.motion import bvh, retarget
from .axes import BLENDER_FROM_BODY, pose_bone_path, rest_orientations


def armature_skeleton(armature_obj):
    """The armature's rest skeleton in the body frame, bones ordered parents first, and the bones."""
    arm = armature_obj.data
    bones = list(arm.bones)
    roots = [b for b in bones if b.parent is None]
    if len(roots) != 1:
        raise InputError(f"Armature '{armature_obj.name}' must have exactly one root bone to receive mocap "
                         f"(it has {len(roots)}).")
    order = []
    stack = [roots[0]]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(list(b.children)))
    index = {b.name: i for i, b in enumerate(order)}
    heads = np.array([b.head_local for b in order], dtype=np.float64)
    tails = np.array([b.tail_local for b in order], dtype=np.float64)
    M = BLENDER_FROM_BODY
    skel = retarget.Skeleton(
        [b.name for b in order],
        np.array([index[b.parent.name] if b.parent else -1 for b in order]),
        heads @ M,            # row vectors: p_body = M^T p_blender
        tails @ M,
    )
    rest_rot = rest_orientations(armature_obj, [b.name for b in order])
    return skel, order, rest_rot


def bone_basis(rotations, root_translation, rest_rot):
    """Pose-bone quaternions (F×J×4, w x y z) and root location (F×3) in each bone's rest frame, from
    body-frame local rotations (F×J×3×3, world-aligned axes) and the root's translation (F×3)."""
    M = BLENDER_FROM_BODY
    Rb = M @ rotations @ M.T                                     # same rotations, armature space
    basis = np.swapaxes(rest_rot, -1, -2)[None] @ Rb @ rest_rot[None]
    quats = retarget.continuous_quats(retarget.mat_to_quat(basis))
    loc = np.einsum("ba,fb->fa", rest_rot[0], root_translation @ M.T)   # B_root^T (M t)
    return quats, loc


def _new_fcurve(channelbag, data_path, index, group):
    try:
        return channelbag.fcurves.new(data_path, index=index, group_name=group.name)
    except TypeError:  # Blender 4.5: no group_name argument
        fc = channelbag.fcurves.new(data_path, index=index)
        fc.group = group
        return fc


def _write_action(name, armature_obj, bones, quats, loc):
    F = quats.shape[0]
    action = bpy.data.actions.new(name)
    slot = action.slots.new(id_type='OBJECT', name=armature_obj.name)
    layer = action.layers.new("Layer")
    strip = layer.strips.new(type='KEYFRAME')
    bag = strip.channelbag(slot, ensure=True)
    frames = 1.0 + np.arange(F, dtype=np.float64)
    co = np.empty((F, 2), dtype=np.float32)
    co[:, 0] = frames

    def curve(path, index, group, values):
        fc = _new_fcurve(bag, path, index, group)
        fc.keyframe_points.add(F)
        co[:, 1] = values
        fc.keyframe_points.foreach_set("co", co.ravel())
        fc.update()

    for j, bone in enumerate(bones):
        group = bag.groups.new(bone.name)
        path = pose_bone_path(bone.name)
        if j == 0:
            for c in range(3):
                curve(f"{path}.location", c, group, loc[:, c])
        for c in range(4):
            curve(f"{path}.rotation_quaternion", c, group, quats[:, j, c])
    return action, slot


def _clip_name(path):
    return os.path.splitext(os.path.basename(str(path)))[0] or "Mocap"


def _mocap_end(ad, skip):
    """Last frame of the strips already on the armature's tracks (other than ``skip``), or None."""
    ends = [st.frame_end for t in ad.nla_tracks if t.name != skip for st in t.strips]
    return max(ends) if ends else None


def apply_mocap(armature_obj, paths, scene=None, progress=None, stack=False):
    """Retarget the BVH files ``paths`` onto ``armature_obj`` and push each to its own NLA track.

    Every file is parsed and retargeted before the scene changes, so a malformed file (InputError naming
    its line) adds nothing. Clips are laid one after another, or all at the scene's first frame with
    ``stack``. Returns the warnings (unmapped bones that carry motion, …), one message per problem.
    """
    from .build import PHOTO_POSE

    scene = scene or bpy.context.scene
    if armature_obj is None or armature_obj.type != 'ARMATURE':
        raise InputError("Select the character's armature to apply mocap to.")
    paths = list(paths)
    if not paths:
        raise InputError("No motion files were given.")
    fps = scene.render.fps / scene.render.fps_base
    skel, bones, rest_rot = armature_skeleton(armature_obj)
    results = []
    for k, path in enumerate(paths):
        if progress:
            progress(k / (2 * len(paths)), f"Reading {os.path.basename(str(path))}")
        clip = bvh.load_bvh(path)
        results.append((path, retarget.retarget(clip, skel, fps=fps)))

    warnings = []
    ad = armature_obj.animation_data or armature_obj.animation_data_create()
    previous = ad.action
    if previous is not None:
        previous.use_fake_user = True
        ad.action = None
    for pb in armature_obj.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    first = scene.frame_start
    last = None if stack else _mocap_end(ad, PHOTO_POSE)
    start = first if last is None else int(np.floor(last)) + 1
    end = start
    for k, (path, res) in enumerate(results):
        if progress:
            progress(0.5 + k / (2 * len(results)), f"Keying {_clip_name(path)}")
        quats, loc = bone_basis(res.rotations, res.root_translation, rest_rot)
        name = _clip_name(path)
        action, slot = _write_action(name, armature_obj, bones, quats, loc)
        action["charphoto_mocap"] = json.dumps({
            "file": os.path.basename(str(path)), "naming": res.source_convention, "up": res.source_up,
            "units": res.source_units, "leg_ratio": res.leg_ratio, "frames": res.n_frames, "fps": res.fps})
        track = ad.nla_tracks.new()
        track.name = name
        strip = track.strips.new(action.name, int(start), action)
        if getattr(strip, "action_slot", None) != slot:
            strip.action_slot = slot
        strip.extrapolation = 'NOTHING'
        end = max(end, strip.frame_end)
        if not stack:
            start = int(np.floor(strip.frame_end)) + 1
        warnings.extend(res.warnings)
    ad.action = None
    if scene.frame_end < end:
        scene.frame_end = int(np.ceil(end))
    if progress:
        progress(1.0, "Mocap applied")
    return warnings

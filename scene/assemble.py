"""Put a core ``Character`` into the open scene: rig, textured mesh, photo camera, mocap — all or nothing.

Whatever this adds is recorded; if any step fails, everything it added is removed again before the error
goes on, so a failed Add leaves the user's file as it was.
"""

from dataclasses import dataclass

import bpy

from . import build, camera, material

# The ID collections a character build can add to.
_ID_KINDS = ("objects", "meshes", "armatures", "materials", "images", "actions", "cameras", "collections", "texts",
             "node_groups")  # Rigify adds a UI script (text) and widget meshes


@dataclass
class CharacterObjects:
    collection: object
    armature: object
    mesh: object
    camera: object = None
    control_rig: object = None  # the Rigify rig when asked for (scene/rigify.py); mocap stays on ``armature``


def _snapshot():
    return {kind: set(getattr(bpy.data, kind)[:]) for kind in _ID_KINDS}


def _remove_added(before):
    # objects first (they hold the data), collections last
    for kind in _ID_KINDS:
        coll = getattr(bpy.data, kind)
        for idb in [i for i in coll[:] if i not in before[kind]]:
            try:
                coll.remove(idb)
            except (ReferenceError, RuntimeError):
                pass


def add_character_to_scene(character, context, photo_path=None, location=(0.0, 0.0, 0.0), photo_pose=False,
                           mocap=(), mocap_stack=False, rig="plain"):
    """Build ``character`` at ``location``; returns (CharacterObjects, warnings). ``rig``: "plain" (the deform
    armature) or "rigify" (Rigify controls bound on top of it, ``scene/rigify.py``)."""
    before = _snapshot()
    warnings = []
    try:
        arm, mesh = build.build_character(character, context)
        coll = arm.users_collection[0]
        arm.location = location
        cam = None
        if character.camera is not None:
            cam = camera.add_photo_camera(character.camera, coll, parent=arm, photo_path=photo_path,
                                          warnings=warnings)
        if mocap:
            from .mocap import apply_mocap

            warnings += list(apply_mocap(arm, list(mocap), scene=context.scene, stack=mocap_stack))
        if photo_pose:
            build.show_photo_pose(arm, True)
        control = None
        if rig == "rigify":
            from .rigify import add_rigify_controls

            control, notes, _ = add_rigify_controls(character, arm, mesh, context)
            warnings += notes
        for ob in context.view_layer.objects:
            ob.select_set(False)
        top = control or arm
        top.select_set(True)
        mesh.select_set(True)
        context.view_layer.objects.active = top
        return CharacterObjects(coll, arm, mesh, cam, control), warnings
    except BaseException:
        _remove_added(before)
        raise


def texture_image(objs):
    """The baked image of a built character, or None."""
    mat = objs.mesh.active_material
    if mat is None or mat.node_tree is None:
        return None
    node = next((n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE" and n.image is not None), None)
    return node.image if node else None


def save_texture(objs, path):
    """Save the character's texture as PNG at ``path``; returns the path, or None without a texture."""
    img = texture_image(objs)
    if img is None:
        return None
    material.save_texture_png(img, path)
    return path

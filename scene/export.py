"""Exports through Blender's own exporters: glTF binary (skin, texture, NLA clips) and FBX, with the texture
PNG beside them.

``bone_names="mixamo"`` writes the skeleton under Mixamo's names (``mixamorig:Hips``, …, see
``rigging/bone_roles.engine_names``) so game engines' humanoid mapping and retargeters recognise it: the bones are
renamed for the export only (Blender renames the vertex groups and the animation paths with them) and get their
built-in names back afterwards, so the .blend keeps them.

What the user can fix (a folder that does not exist or cannot be written) is checked first and raised as an
``InputError``. After that, an exporter's failure is Blender's or ours, never the user's: its ``RuntimeError``
(whose text holds the exporter's own traceback) becomes an ``InternalError`` chained to it, which the
operators' error net and the batch script log with the traceback. Axes: the exporters convert Blender's Z-up
to glTF's Y-up themselves (``export_yup``); the scene holds nothing in the body frame.
"""

import os
import re
from contextlib import contextmanager

import bpy

from ..errors import InputError, InternalError
from .rigify import deforming_with

_CHANNELS = ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle", "scale")
FORMATS = {"GLB": ".glb", "FBX": ".fbx"}


@contextmanager
def _pose_kept(armature):
    """Restore the armature's pose channels afterwards: the exporters evaluate every NLA track (muted ones
    included) and leave the bones at whatever the last one wrote."""
    saved = [(pb, [tuple(getattr(pb, c)) for c in _CHANNELS]) for pb in armature.pose.bones]
    try:
        yield
    finally:
        for pb, values in saved:
            for c, v in zip(_CHANNELS, values):
                setattr(pb, c, v)


@contextmanager
def _selection_kept(context):
    """Restore the selection and the active object afterwards (the exporters work on the selection)."""
    layer = context.view_layer
    active = layer.objects.active
    selected = [ob for ob in layer.objects if ob.select_get()]
    try:
        yield
    finally:
        for ob in layer.objects:
            ob.select_set(ob in selected)
        layer.objects.active = active


BONE_NAMINGS = ("builtin", "mixamo")


@contextmanager
def _bone_names(armature, naming):
    """Rename the armature's bones to an engine naming while exporting, then back."""
    if naming in (None, "builtin"):
        yield
        return
    if naming not in BONE_NAMINGS:
        raise InputError(f"Unknown bone naming '{naming}': choose {' or '.join(BONE_NAMINGS)}.")
    from ..rigging.motion.bone_roles import engine_names
    from .mocap import armature_skeleton

    skel, _, _ = armature_skeleton(armature)
    bones = armature.data.bones
    renamed = []
    try:
        for old, new in engine_names(skel, naming).items():
            bones[old].name = new
            renamed.append((new, old))
        yield
    finally:
        for new, old in reversed(renamed):
            bones[new].name = old


@contextmanager
def _other_armatures_set_aside(context, keep):
    """Take the scene's other armatures (a Rigify control rig and its metarig) out of the scene while exporting,
    then put them back where they were, hidden as they were. Blender's glTF exporter keeps every armature
    object as a node, and so the skinned mesh under it (the validator's NODE_SKINNED_MESH_NON_ROOT), as soon as
    any armature in the scene, selected or not, has more than one root bone: a Rigify rig has dozens."""
    scene = context.scene
    colls = [scene.collection] + list(scene.collection.children_recursive)
    aside = []
    for ob in [o for o in scene.objects if o.type == "ARMATURE" and o is not keep]:
        aside.append((ob, [c for c in colls if ob.name in c.objects], ob.hide_get()))
    for ob, where, _ in aside:
        for c in where:
            c.objects.unlink(ob)
    try:
        yield
    finally:
        for ob, where, hidden in aside:
            for c in where:
                c.objects.link(ob)
            ob.hide_set(hidden)


def _select_only(context, objs):
    for ob in context.view_layer.objects:
        ob.select_set(False)
    for ob in objs:
        ob.select_set(True)
    context.view_layer.objects.active = objs[0]


def check_writable(path):
    """InputError unless ``path``'s folder exists and can be written."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(f"Cannot export to {path}: the folder {folder} does not exist.")
    if not os.access(folder, os.W_OK):
        raise InputError(f"Cannot export to {path}: the folder {folder} is not writable.")


def exporter_reason(text):
    """The reason in the text of an operator's ``RuntimeError``: Blender's report, which for a Python
    exporter is "Error: Python: Traceback …", the exception line, then "Location: …". '' when it has none."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("Location:")]
    exc = [ln for ln in lines if re.match(r"^[A-Za-z_][\w.]*(Error|Exception|Warning)\b", ln)]
    reason = (exc or lines or [""])[-1]
    return re.sub(r"^Error:\s*(Python:\s*)?", "", reason)


def _run_exporter(file_format, exporter, path, **kwargs):
    try:
        exporter(filepath=path, **kwargs)
    except RuntimeError as err:
        raise InternalError(f"{file_format} export to {path} failed inside Blender's exporter: "
                            f"{exporter_reason(str(err)) or 'it gave no reason'}") from err
    if not os.path.isfile(path):
        raise InternalError(f"{file_format} export to {path} wrote no file.")
    return path


def export_glb(context, armature, mesh, path, bone_names="builtin"):
    """``path`` (.glb) with the skinned mesh, its texture and every NLA track as an animation."""
    check_writable(path)
    with deforming_with(mesh, armature), _other_armatures_set_aside(context, armature), _pose_kept(armature), \
            _bone_names(armature, bone_names):
        _select_only(context, [armature, mesh])
        return _run_exporter(
            "glTF", bpy.ops.export_scene.gltf, path, export_format="GLB", use_selection=True, export_skins=True,
            export_animations=True, export_animation_mode="NLA_TRACKS", export_yup=True,
            export_apply=False, export_cameras=False, export_lights=False,
            # the skinned mesh as a root node: glTF ignores a skinned mesh's parents, and the Khronos
            # validator warns (NODE_SKINNED_MESH_NON_ROOT) when it has one
            export_armature_object_remove=True)


def export_fbx(context, armature, mesh, path, bone_names="builtin"):
    """``path`` (.fbx) with the armature, the skinned mesh, embedded texture and baked NLA strips."""
    check_writable(path)
    with deforming_with(mesh, armature), _pose_kept(armature), _bone_names(armature, bone_names):
        _select_only(context, [armature, mesh])
        return _run_exporter(
            "FBX", bpy.ops.export_scene.fbx, path, use_selection=True, object_types={"ARMATURE", "MESH"}, add_leaf_bones=False,
            bake_anim=True, bake_anim_use_nla_strips=True, bake_anim_use_all_actions=False,
            bake_anim_simplify_factor=0.0,  # every frame as baked: the default key reduction moves vertices ~1.5 mm
            path_mode="COPY", embed_textures=True, armature_nodetype="NULL")


def export_character(context, objs, path, file_format="GLB", bone_names="builtin"):
    """Export the character ``objs`` (``assemble.CharacterObjects``) to ``path`` in ``file_format`` (GLB, FBX),
    with its texture as ``<stem>_texture.png`` beside it; the selection and active object are kept. ``bone_names``:
    "builtin" or "mixamo" (the exported skeleton's naming).

    ``path`` is the user's choice (the file browser marks an existing file, as Blender's exporters do); the
    texture beside it is not, so an existing ``<stem>_texture.png`` is never overwritten: the texture then gets
    the first free ``<stem>_texture.001.png`` … name (the .glb and .fbx embed it either way).

    Returns the paths written.
    """
    from ..output_files import free_path
    from .assemble import save_texture

    if file_format not in FORMATS:
        raise InputError(f"Unknown export format '{file_format}': choose {' or '.join(FORMATS)}.")
    path = bpy.path.ensure_ext(path, FORMATS[file_format])
    check_writable(path)
    export = export_fbx if file_format == "FBX" else export_glb
    with _selection_kept(context):
        written = [export(context, objs.armature, objs.mesh, path, bone_names=bone_names)]
    tex = save_texture(objs, free_path(os.path.splitext(path)[0] + "_texture.png"))
    return written + ([tex] if tex else [])

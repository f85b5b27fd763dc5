"""One headless job in Blender: a fresh scene, the character in it, its exports and preview."""

import os

import bpy

from . import assemble, export, preview


def build_and_export(character, out_dir, formats, mocap=(), photo_pose=False, preview_picture=True,
                     preview_video=False, mocap_stack=False, bone_names="builtin", rig="plain"):
    """Build ``character`` in an empty scene and write the requested files into ``out_dir``.

    Returns (file names written, warnings). The texture is also saved as ``<name>_texture.png``
    beside the exports, so the .glb/.fbx and the PNG can be used outside Blender.
    """
    bpy.ops.wm.read_homefile(use_empty=True)
    context = bpy.context
    photo = character.metadata.get("photo")
    objs, warnings = assemble.add_character_to_scene(character, context, photo_path=photo, location=(0, 0, 0),
                                                     photo_pose=photo_pose, mocap=list(mocap),
                                                     mocap_stack=mocap_stack, rig=rig)
    files = []
    tex = assemble.save_texture(objs, os.path.join(out_dir, f"{character.name}_texture.png"))
    if tex:
        files.append(os.path.basename(tex))
    if "glb" in formats:
        export.export_glb(context, objs.armature, objs.mesh, os.path.join(out_dir, f"{character.name}.glb"),
                           bone_names=bone_names)
        files.append(f"{character.name}.glb")
    if "fbx" in formats:
        export.export_fbx(context, objs.armature, objs.mesh, os.path.join(out_dir, f"{character.name}.fbx"),
                           bone_names=bone_names)
        files.append(f"{character.name}.fbx")
    if preview_picture:
        preview.render_preview(objs.collection, photo, os.path.join(out_dir, "preview.png"))
        files.append("preview.png")
    if preview_video:
        from .preview_video import render_preview_video

        res = render_preview_video(objs, os.path.join(out_dir, "preview"), resolution=480)
        files += [os.path.basename(res["file"]), os.path.basename(res["frames_dir"])]
    if "blend" in formats:
        # last, so the packed texture and every action are in it; relative paths stay valid beside it
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(out_dir, f"{character.name}.blend"), compress=True)
        files.append(f"{character.name}.blend")
    return files, warnings

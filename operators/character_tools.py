"""Operators on a character already in the scene: apply mocap, re-bake the texture, export.

Each collects its settings, calls one ``scene/`` function and reports; errors go through the net in
``operators/base.py``.
"""

import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, StringProperty
from bpy.types import OperatorFileListElement
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .base import CHARACTER_PROP, CharacterOperator, character_objects, find_character  # noqa: F401  (public)


class CHARPHOTO_OT_apply_mocap(CharacterOperator, ImportHelper):
    """Retarget BVH motion files onto the selected character, one NLA track per file"""

    bl_idname = "charphoto.apply_mocap"
    bl_label = "Apply Mocap (BVH)"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    files: CollectionProperty(type=OperatorFileListElement, options={"HIDDEN", "SKIP_SAVE"})
    directory: StringProperty(subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"})
    stack: BoolProperty(name="Stack at Frame 1", default=False,
                        description="Start every clip at the scene's first frame (for blending in the NLA) "
                                    "instead of one after another")

    def run(self, context):
        from ..scene.mocap import apply_mocap

        names = [f.name for f in self.files if f.name] or [os.path.basename(self.filepath)]
        folder = bpy.path.abspath(self.directory or os.path.dirname(self.filepath))
        paths = [os.path.join(folder, n) for n in names]
        warnings = apply_mocap(find_character(context)[0], paths, scene=context.scene, stack=self.stack)
        for w in warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"Applied {len(paths)} clip(s) as NLA tracks")
        return {"FINISHED"}


class CHARPHOTO_OT_rebake(CharacterOperator):
    """Project the character's photo onto it again at another texture size (the same UVs; the existing texture
    where the photo does not show the surface)"""

    bl_idname = "charphoto.rebake"
    bl_label = "Re-bake Texture"
    bl_options = {"REGISTER", "UNDO"}  # a redo re-runs it synchronously: seconds, not a job

    size: EnumProperty(name="Size", items=[("1024", "1024 px", ""), ("2048", "2048 px", ""),
                                           ("4096", "4096 px", "")], default="4096")

    def run(self, context):
        from ..scene.rebake import rebake_texture

        rebake_texture(character_objects(context), int(self.size))
        self.report({"INFO"}, f"Texture re-baked at {self.size}×{self.size}")
        return {"FINISHED"}


class CHARPHOTO_OT_export(CharacterOperator, ExportHelper):
    """Export the selected character (skin, texture, NLA clips) as glTF binary or FBX"""

    bl_idname = "charphoto.export_character"
    bl_label = "Export Character"
    bl_options = {"REGISTER"}

    filename_ext = ".glb"
    filter_glob: StringProperty(default="*.glb;*.fbx", options={"HIDDEN"})
    file_format: EnumProperty(name="Format", items=[("GLB", "glTF binary (.glb)", ""), ("FBX", "FBX (.fbx)", "")],
                              default="GLB")
    bone_names: EnumProperty(name="Bone Names", default="builtin",
                             items=[("builtin", "Built-in", "The character's own bone names, as in the .blend"),
                                    ("mixamo", "Mixamo", "Mixamo's names (mixamorig:Hips, ...), which game engines' "
                                                         "humanoid mapping and retargeters recognise")])

    def check(self, context):
        ext = ".fbx" if self.file_format == "FBX" else ".glb"
        if self.filename_ext != ext:
            self.filename_ext = ext
        return super().check(context)

    def run(self, context):
        from ..scene.export import export_character

        written = export_character(context, character_objects(context), bpy.path.abspath(self.filepath),
                                   self.file_format, bone_names=self.bone_names)
        tex = f"; texture: {os.path.basename(written[1])}" if len(written) > 1 else ""
        self.report({"INFO"}, f"Exported {os.path.basename(written[0])}{tex}")
        return {"FINISHED"}


classes = (CHARPHOTO_OT_apply_mocap, CHARPHOTO_OT_rebake, CHARPHOTO_OT_export)

"""The sidebar tab for a selected character: show the photo pose, apply mocap, re-bake, export."""

import bpy

from ..scene.selection import find_character


class CHARPHOTO_PT_character(bpy.types.Panel):
    bl_label = "Character from Photo"
    bl_idname = "CHARPHOTO_PT_character"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Character"

    def draw(self, context):
        layout = self.layout
        arm, mesh = find_character(context)
        if arm is None:
            layout.label(text="Select a character, or:")
            layout.operator("charphoto.add_character", icon="ADD")
            layout.operator("charphoto.add_character", text="Add with Rigify Controls",
                            icon="OUTLINER_OB_ARMATURE").rigify_controls = True
            return
        layout.label(text=arm.name, icon="OUTLINER_OB_ARMATURE")
        ad = arm.animation_data
        tracks = [t for t in ad.nla_tracks] if ad else []
        photo = next((t for t in tracks if t.name == "Photo Pose"), None)
        if photo is not None:
            layout.prop(photo, "mute", text="Photo pose off" if photo.mute else "Photo pose on", toggle=True,
                        invert_checkbox=True)
        clips = [t for t in tracks if t is not photo]
        col = layout.column(align=True)
        col.operator("charphoto.apply_mocap", icon="ARMATURE_DATA")
        for t in clips:
            col.label(text=t.name, icon="NLA")
        layout.operator("charphoto.rebake", icon="TEXTURE")
        layout.operator("charphoto.export_character", icon="EXPORT")
        layout.operator("charphoto.preview_video", icon="RENDER_ANIMATION")


classes = (CHARPHOTO_PT_character,)

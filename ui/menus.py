"""The Add → Character from Photo entry in the 3D viewport."""

import bpy


def draw_add_menu(self, context):
    self.layout.operator("charphoto.add_character", text="Character from Photo", icon="OUTLINER_OB_ARMATURE")


def register_menus():
    bpy.types.VIEW3D_MT_add.append(draw_add_menu)


def unregister_menus():
    bpy.types.VIEW3D_MT_add.remove(draw_add_menu)


classes = ()

"""Blender UI: preferences, menus and panels (bpy)."""

from . import menus, preferences

classes = preferences.classes + menus.classes


def register_menus():
    menus.register_menus()


def unregister_menus():
    menus.unregister_menus()

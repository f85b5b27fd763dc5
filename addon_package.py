"""The extension's package name as Blender registered it (``bl_ext.<repo>.character_from_photo``)."""

PACKAGE = __package__

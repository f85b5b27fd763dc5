"""Operators (bpy): thin wrappers that validate input, call the core and report domain errors."""

from . import add_character, character_tools, preview_video

classes = add_character.classes + character_tools.classes + preview_video.classes

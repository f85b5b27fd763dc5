"""Operators (bpy): thin wrappers that validate input, call the core and report domain errors."""

from . import add_character, character_tools

classes = add_character.classes + character_tools.classes

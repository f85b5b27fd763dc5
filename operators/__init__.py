"""Operators (bpy): thin wrappers that validate input, call the core and report domain errors."""

from . import add_character

classes = add_character.classes

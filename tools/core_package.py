"""The repository's bpy-free core as the package ``character_from_photo``, without running the extension's
``__init__`` (which needs bpy): for tools, benchmarks and fixture scripts run in a plain Python."""

import importlib.machinery
import os
import sys
import types

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "character_from_photo"


def install(root=ROOT):
    """Register the package alias (once) and return it."""
    if PKG not in sys.modules:
        pkg = types.ModuleType(PKG)
        pkg.__path__ = [root]
        pkg.__spec__ = importlib.machinery.ModuleSpec(PKG, None, is_package=True)
        pkg.__spec__.submodule_search_locations = pkg.__path__
        sys.modules[PKG] = pkg
    return sys.modules[PKG]

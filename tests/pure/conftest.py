"""Pure tier: the bpy-free core, imported as the package ``character_from_photo`` without running the
extension's ``__init__`` (which needs bpy). The session fails if anything imported bpy."""

import importlib.machinery
import sys
import types
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = "character_from_photo"


def _install_package_alias():
    if PKG in sys.modules:
        return
    pkg = types.ModuleType(PKG)
    pkg.__path__ = [str(ROOT)]
    pkg.__spec__ = importlib.machinery.ModuleSpec(PKG, None, is_package=True)
    pkg.__spec__.submodule_search_locations = pkg.__path__
    sys.modules[PKG] = pkg


_install_package_alias()


@pytest.fixture(scope="session", autouse=True)
def _no_bpy_in_pure_tier():
    yield
    assert "bpy" not in sys.modules, f"the pure tier imported bpy ({sys.modules.get('bpy')}): the core must stay bpy-free"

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


# The reference implementations the parity tests compare against (requirements/oracle.txt). Tests guard
# them with importorskip so single files still run elsewhere, but a suite run without them would turn the
# parity proofs into silent skips: refuse to start instead (CHARPHOTO_ALLOW_MISSING_ORACLES=1 to override).
ORACLE_MODULES = ("torch", "smplx", "anny", "onnx", "tflite_runtime")


def pytest_sessionstart(session):
    import importlib.util
    import os

    missing = [m for m in ORACLE_MODULES if importlib.util.find_spec(m) is None]
    if missing and os.environ.get("CHARPHOTO_ALLOW_MISSING_ORACLES") != "1":
        pytest.exit(f"the pure tier needs the reference packages {missing} (requirements/oracle.txt): "
                    "run 'make env' and use .venv/bin/python", returncode=1)

"""Pure tier: the bpy-free core, imported as the package ``character_from_photo`` without running the
extension's ``__init__`` (which needs bpy). The session fails if anything imported bpy."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

sys.path.insert(0, str(ROOT / "tools"))
import core_package  # noqa: E402  (tools/core_package.py: the same alias the tools use)

core_package.install(str(ROOT))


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

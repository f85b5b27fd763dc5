"""Fixtures shared by both tiers (no bpy here)."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Test-support modules (synthetic model files, the photo renderer) live in tests/fixtures.
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))

from photo_fixture import rendered_photos  # noqa: E402,F401  (rendered test photos, both tiers)


@pytest.fixture(scope="session")
def repo_root():
    return ROOT

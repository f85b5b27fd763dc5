"""Blender tier: the real bpy module, the extension registered the way Blender registers extensions.

Blender's user folders point into a temporary directory before bpy is imported, so the tests never
touch a developer's own Blender setup. The repository is exposed through a local extensions repository
(a folder holding a link named after the extension id) and enabled with ``preferences.addon_enable``,
so it is imported as ``bl_ext.charphoto_dev.character_from_photo`` exactly as an installed extension.
"""

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXT_ID = "character_from_photo"
REPO_MODULE = "charphoto_dev"
ADDON_MODULE = f"bl_ext.{REPO_MODULE}.{EXT_ID}"

_HOME = Path(tempfile.mkdtemp(prefix="charphoto-blender-"))
for _var in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS", "BLENDER_USER_DATAFILES"):
    os.environ[_var] = str(_HOME / _var.lower())

import bpy  # noqa: E402  (must follow the environment set-up above)


def _enable_extension():
    repo_dir = _HOME / "dev_repo"
    repo_dir.mkdir(exist_ok=True)
    link = repo_dir / EXT_ID
    if not link.exists():
        link.symlink_to(ROOT, target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    if REPO_MODULE not in [r.module for r in repos]:
        repos.new(name=REPO_MODULE, module=REPO_MODULE, custom_directory=str(repo_dir), source="USER")
    result = bpy.ops.preferences.addon_enable(module=ADDON_MODULE)
    assert result == {"FINISHED"}, f"could not enable {ADDON_MODULE}: {result}"
    return sys.modules[ADDON_MODULE]


@pytest.fixture(scope="session")
def blender_home():
    return _HOME


@pytest.fixture(scope="session")
def addon():
    """The enabled extension's top-level module (``bl_ext.charphoto_dev.character_from_photo``)."""
    mod = _enable_extension()
    yield mod


@pytest.fixture(scope="module")
def batch_script():
    """``batch.py`` loaded for this test module (``extension_modules.load_batch_script``)."""
    from extension_modules import load_batch_script

    return load_batch_script()


@pytest.fixture(scope="module")
def job(addon, repo_root, tmp_path_factory):
    """A learned job on disk for this test module: the stand-in models, the SMPL file and the cut-out photo
    (``learned_job.write_learned_job``; needs ``onnx``, which every dev environment has)."""
    from extension_modules import ext_module
    from learned_job import write_learned_job

    return write_learned_job(str(tmp_path_factory.mktemp("learned")), lambda n: ext_module(addon, n),
                             repo_root / "build" / "test-fixtures")


@pytest.fixture
def clean_scene(addon):
    """An empty scene for each test; preferences and the enabled extension survive the reset."""
    bpy.ops.wm.read_homefile(use_empty=True)
    yield bpy.context.scene


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_HOME, ignore_errors=True)
    global _EXIT_STATUS
    _EXIT_STATUS = int(exitstatus)


_EXIT_STATUS = 0


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Leave without C++ static destructors: the bpy 4.5 module deadlocks in one (``~GlobalState`` waits on a
    worker thread) at the exit of any process that generated a Rigify rig. The results are written and the
    Python exit handlers run; the exit status is pytest's."""
    import atexit

    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_EXIT_STATUS)

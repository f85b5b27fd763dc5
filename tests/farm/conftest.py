"""Farm tier: the farm tool driven by the real engines (a one-node Slurm on localhost, the openjd CLI) running
the real batch (tools/charphoto, the .venv's bpy) on photos the tests render. Nothing here is mocked; a
missing engine fails the tier, naming its installer, instead of skipping."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from farm_helpers import SOURCES  # noqa: E402
from slurm_cluster import SlurmCluster, missing_tools  # noqa: E402


@pytest.fixture(scope="session")
def make_photos(rendered_photos):
    """make_photos(folder, names): each name a copy of a rendered photo (two kinds, alternating)."""
    items = {i["name"]: i for i in rendered_photos}

    def make(folder, names):
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for k, name in enumerate(names):
            shutil.copyfile(items[SOURCES[k % len(SOURCES)]]["photo"], folder / name)
        return folder

    return make


@pytest.fixture(scope="session")
def openjd_cli():
    exe = Path(os.environ.get("CHARPHOTO_OPENJD", ROOT / ".venvfarm" / "bin" / "openjd"))
    if not exe.exists():
        pytest.fail(f"{exe} not found: 'make env-farm' builds .venvfarm (requirements/farm.txt)")
    return str(exe)


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """A running one-node Slurm cluster (its SLURM_CONF in ``.env``); every daemon stopped afterwards."""
    missing = missing_tools()
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: tools/install_slurm.sh installs Debian's slurmctld, slurmd, "
                    "slurm-client and munge")
    if os.geteuid() != 0:
        pytest.fail("the test cluster runs its daemons as root (SlurmUser=root)")
    # a short path: munge's socket path must fit in a sockaddr_un
    base = Path(subprocess.check_output(["mktemp", "-d", "/tmp/charphoto-slurm-XXXXXX"], text=True).strip())
    cluster = SlurmCluster(base)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()
        alive = [n for n, p in cluster.procs.items() if p.poll() is None] + cluster.descendants()
        shutil.rmtree(base, ignore_errors=True)
        assert not alive, f"still running after stop: {alive}"

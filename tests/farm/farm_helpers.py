"""What the farm tests share: the farm tool as a subprocess and the batch options they use."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# cheap characters: what the farm is tested on is the scheduling, not the quality
BATCH_OPTS = ["--format", "glb", "--texture", "1024", "--faces", "8000", "--no-preview"]
SOURCES = ("a_pose_average", "walking_slim_skirt")  # the rendered photos the test photos copy


# where tools/charphoto's batch stages a result before it goes into the output folder (output_files.staging_dir:
# Blender's extension user folder, ``…/character_from_photo/jobs/<stem>-*``); the output folder itself never
# holds a partial result
JOBS = Path(os.environ.get("CHARPHOTO_USER_EXTENSIONS", ROOT / "build" / "charphoto-user" / "extensions"))


def building(stem, since):
    """Whether the batch is building photo ``stem``: a staging folder of that photo made after ``since``."""
    found = []
    for p in JOBS.glob(f".user/*/*/jobs/{stem}-*"):
        try:
            found.append(p.stat().st_mtime >= since)
        except OSError:  # installed and removed meanwhile
            pass
    return any(found)


def farm(*args, timeout=600, **kw):
    return subprocess.run([sys.executable, str(ROOT / "farm"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)

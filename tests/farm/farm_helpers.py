"""What the farm tests share: the farm tool as a subprocess and the batch options they use."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# cheap characters: what the farm is tested on is the scheduling, not the quality
BATCH_OPTS = ["--format", "glb", "--texture", "1024", "--faces", "8000", "--no-preview"]
SOURCES = ("a_pose_average", "walking_slim_skirt")  # the rendered photos the test photos copy


def farm(*args, timeout=600, **kw):
    return subprocess.run([sys.executable, str(ROOT / "farm"), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)

"""How a task starts the batch: the site's Blender, or a launcher that takes the batch's own arguments."""

import os
import shlex

from .errors import FarmError

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)  # the extension (or the repository) that holds batch.py
BATCH_SCRIPT = os.path.join(ROOT, "batch.py")
DEV_LAUNCHER = os.path.join(ROOT, "tools", "charphoto")


def default_blender():
    """A development checkout's launcher (tools/charphoto, the dev environment's bpy); an installed
    extension has none, and a site names its Blender."""
    return DEV_LAUNCHER if os.path.isfile(DEV_LAUNCHER) else "blender"


def batch_command(spec, batch_script=BATCH_SCRIPT):
    """The command a task runs, before the batch's own arguments.

    ``spec`` is a Blender executable (``/opt/blender-4.5/blender``: it gets ``-b --factory-startup
    --python-exit-code 1 --python batch.py --``) or a command line that takes the batch's arguments as they
    are (``tools/charphoto``, or ``apptainer exec blender.sif blender -b ... --python batch.py --``)."""
    if not spec or not spec.strip():
        raise FarmError("--blender: empty; give the Blender executable of your nodes")
    # an existing path is one word, spaces and backslashes included (Windows workers)
    words = [spec] if os.path.exists(spec) else shlex.split(spec)
    prog = os.path.basename(words[0]).lower()
    if prog.endswith(".exe"):
        prog = prog[:-4]
    if prog == "blender" and "--python" not in words:
        words += ["-b", "--factory-startup", "--python-exit-code", "1", "--python", batch_script, "--"]
    return words

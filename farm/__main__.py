"""``python3 path/to/farm ...``: run the farm tool without installing anything."""

import os
import sys

# Run as a folder, sys.path[0] is this folder itself, where a module could shadow the standard library:
# import the package from the folder above instead.
_here = os.path.dirname(os.path.abspath(__file__))
if sys.path and os.path.abspath(sys.path[0] or ".") == _here:
    sys.path[0] = os.path.dirname(_here)
else:
    sys.path.insert(0, os.path.dirname(_here))

from farm.cli import main  # noqa: E402

sys.exit(main())

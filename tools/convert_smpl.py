"""Convert the user's official SMPL pickle into a plain-array .npz the extension reads without pickle.

Run: .venv/bin/python tools/convert_smpl.py SMPL_NEUTRAL.pkl [out.npz] [--betas 10]

The pickle is read through the restricted unpickler of rigging/body/smpl.py (chumpy and scipy objects become
plain arrays; anything else refuses the file). The .npz holds only numeric arrays (``np.load`` with
``allow_pickle=False`` reads it) and is for the user's own machine: SMPL's licence forbids redistribution.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)
PKG = "character_from_photo"
core_package.install()

from character_from_photo.errors import CharPhotoError  # noqa: E402
from character_from_photo.rigging.body import smpl  # noqa: E402


def convert(src, dst=None, n_shape=10):
    src = Path(src)
    dst = Path(dst) if dst else src.with_suffix(".npz")
    model = smpl.SMPLModel.load(src, n_shape=n_shape)
    arrays = model.to_arrays()
    arrays["source_name"] = np.array(src.name)
    np.savez_compressed(dst, **arrays)
    smpl.SMPLModel.load(dst, n_shape=n_shape)  # read it back the way the extension will
    return dst


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src")
    ap.add_argument("dst", nargs="?")
    ap.add_argument("--betas", type=int, default=10, help="shape components to keep (default 10)")
    args = ap.parse_args(argv)
    try:
        out = convert(args.src, args.dst, args.betas)
    except CharPhotoError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

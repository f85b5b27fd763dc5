#!/usr/bin/env python3
"""Benchmark of reading photos (inference/photo.load_photo; target ≤ 1 s for a 24-megapixel phone JPEG).

    .venv/bin/python tools/bench_photo.py [--repeat 3]

Writes, in a temporary folder, a 6000×4000 JPEG (sRGB profile, EXIF orientation 6 like a phone held upright),
the same with a Display-P3 profile (converted to sRGB on reading), and a 16-bit greyscale PNG; prints the best
and median time of each read.
"""

import argparse
import os
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)

sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))


def _photo(w=6000, h=4000):
    """A photo-like 24 MP picture: smooth gradients and texture (JPEG decode time depends on content)."""
    from skimage import data
    from PIL import Image

    base = Image.fromarray(data.astronaut()).resize((w // 4, h // 4), Image.BILINEAR)
    img = np.asarray(base.resize((w, h), Image.BICUBIC)).astype(np.int16)
    rng = np.random.default_rng(0)
    img += rng.integers(-6, 7, size=(h, w, 1), dtype=np.int16)
    return np.clip(img, 0, 255).astype(np.uint8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    core_package.install()
    from PIL import Image, ImageCms

    import photo_variants as pv
    from character_from_photo.inference.photo.load import load_photo

    tmp = tempfile.mkdtemp(prefix="charphoto-bench-photo-")
    rgb = _photo()
    srgb_icc = ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()
    files = {
        "24 MP JPEG, sRGB, EXIF 6": pv.save_with_orientation(rgb, os.path.join(tmp, "phone.jpg"), 6, quality=92,
                                                             icc_profile=srgb_icc),
        "24 MP JPEG, Display P3": pv.save_with_orientation(pv.srgb_to_p3(rgb), os.path.join(tmp, "p3.jpg"), 6,
                                                           quality=92, icc_profile=pv.display_p3_icc()),
    }
    g16 = os.path.join(tmp, "g16.png")
    Image.fromarray(np.asarray(Image.fromarray(rgb).convert("L")).astype(np.uint16) * 257).save(g16)
    files["24 MP PNG, 16-bit grey"] = g16
    for label, path in files.items():
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            photo = load_photo(path)
            times.append(time.perf_counter() - t)
            del photo
        print(f"{label:<28} {os.path.getsize(path) / 1e6:5.1f} MB  best {min(times):.2f} s  "
              f"median {statistics.median(times):.2f} s")
    for f in os.listdir(tmp):
        os.remove(os.path.join(tmp, f))
    os.rmdir(tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())

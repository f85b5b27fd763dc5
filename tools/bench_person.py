"""Benchmark of the person stage on a 1024×1024 photo (target ≤ 0.5 s on a 2-core machine), and the
size of the shipped assets.

    .venv/bin/python tools/bench_person.py [--photo PATH] [--repeat 5] [--threads N]

Without --photo it uses scikit-image's bundled astronaut photo resized into a 1024×1024 frame.
Prints: the cold time (first call: session creation + checksum), the warm median / min, the number of
BlazePose passes a call makes, and the size of every asset family under assets/.
"""

import argparse
import os
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)


def _package():
    core_package.install()


def _default_photo(tmp):
    import numpy as np
    from PIL import Image
    from skimage import data

    person = Image.fromarray(data.astronaut()).resize((900, 900), Image.BILINEAR)
    canvas = Image.new("RGB", (1024, 1024), (120, 130, 140))
    canvas.paste(person, (62, 124))
    path = os.path.join(tmp, "bench_1024.png")
    canvas.save(path)
    assert np.asarray(canvas).shape == (1024, 1024, 3)
    return path


def _dir_size(path):
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)


def main(argv=None):
    ap = argparse.ArgumentParser(description="person stage benchmark")
    ap.add_argument("--photo")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    _package()
    from character_from_photo.inference.photo import blazepose as bp
    from character_from_photo.inference.photo import crops, person
    from character_from_photo.inference.photo.load import load_photo

    with tempfile.TemporaryDirectory() as tmp:
        path = args.photo or _default_photo(tmp)
        photo = load_photo(path)
        print(f"photo: {os.path.basename(path)} {photo.width}×{photo.height}")

        t = time.perf_counter()
        model = bp.default_model(args.threads)
        res = person.detect_person(photo, model=model)
        cold = time.perf_counter() - t

        passes = [0]
        real = model

        class Counting:
            def __call__(self, crop):
                passes[0] += 1
                return real(crop)

        person.detect_person(photo, model=Counting())
        times = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            person.detect_person(photo, model=model)
            times.append(time.perf_counter() - t)
        t = time.perf_counter()
        load_photo(path)
        load_t = time.perf_counter() - t

    crop = crops.sample_square(photo.rgb, *res.roi)
    model(crop)
    t = time.perf_counter()
    for _ in range(5):
        model(crop)
    one_pass = (time.perf_counter() - t) / 5

    print(f"person stage (photo already loaded): cold {cold:.3f} s, warm median {statistics.median(times):.3f} s, "
          f"min {min(times):.3f} s (target ≤ 0.5 s)")
    print(f"photo load: {load_t:.3f} s; BlazePose passes per call: {passes[0]}; one pass: {one_pass * 1000:.1f} ms")
    print(f"person: {res.height_px} px tall, pose score {res.pose_score:.3f}, people seen {res.n_people}")
    _search_cases(person, model)
    assets_dir = os.path.join(ROOT, "assets")
    total = 0
    for fam in sorted(os.listdir(assets_dir)):
        p = os.path.join(assets_dir, fam)
        if os.path.isdir(p):
            size = _dir_size(p)
            total += size
            print(f"assets/{fam}: {size / 1e6:.2f} MB")
    print(f"assets total: {total / 1e6:.2f} MB")
    return 0


def _search_cases(person, model):
    """The search's harder cases: a 256 px person in a 1536² frame, and a 1536² frame with nobody in it."""
    import numpy as np
    from PIL import Image
    from skimage import data

    from character_from_photo.errors import NoPersonError
    from character_from_photo.inference.photo.load import Photo

    small = np.asarray(Image.fromarray(data.astronaut()).resize((256, 256), Image.LANCZOS)) / 255.0
    big = np.full((1536, 1536, 3), 0.5, np.float32)
    big[1100:1356, 200:456] = small
    noise = np.random.default_rng(0).random((1536, 1536, 3)).astype(np.float32)
    for label, rgb in (("256 px person in a 1536² frame", big), ("nobody in a 1536² frame (noise)", noise)):
        passes = [0]

        def counting(crop):
            passes[0] += 1
            return model(crop)

        t = time.perf_counter()
        try:
            found = person.detect_person(Photo("", rgb), model=counting)
            what = f"found, {found.height_px} px tall"
        except NoPersonError:
            what = "no person"
        print(f"{label}: {time.perf_counter() - t:.2f} s, {passes[0]} BlazePose passes, {what}")


if __name__ == "__main__":
    sys.exit(main())

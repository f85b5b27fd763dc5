"""Benchmark of the learned path's surface stage (prints numbers; not a test).

    .venv/bin/python tools/bench_learned.py [--models DIR] [--resolution 256] [--threads 2]

The random-weight PIFu (exported by tools/export_learned.py --random-init into DIR when missing) is run for
every point the coarse-to-fine evaluation asks for, so the cost is the real net's; the values that steer
the refinement come from the analytic slim capsule body (tests/fixtures/learned_standins.py), so the
refinement sees a body-shaped surface. Reported: points evaluated as a fraction of the dense grid, the
occupancy time against the bare query throughput measured in the same run, the image encoding, the whole
geometry stage, the colour query for 100 k vertices, and the peak resident memory.
"""

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))


def _package():
    import importlib.machinery
    import types

    name = "character_from_photo"
    if name not in sys.modules:
        pkg = types.ModuleType(name)
        pkg.__path__ = [str(ROOT)]
        pkg.__spec__ = importlib.machinery.ModuleSpec(name, None, is_package=True)
        pkg.__spec__.submodule_search_locations = pkg.__path__
        sys.modules[name] = pkg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=str(ROOT / "build" / "bench_learned"))
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--start", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--chunk", type=int, default=None, help="points per query run (runner default)")
    a = ap.parse_args(argv)
    _package()
    from character_from_photo.inference.learned import isosurface as surface
    from character_from_photo.inference.learned.registry import check_models
    from character_from_photo.inference.learned.pifu import PIFu
    import learned_standins as S

    if not all(r.ok for r in check_models(a.models)[:4]):
        print("exporting random-weight PIFu into", a.models, flush=True)
        subprocess.run([sys.executable, str(ROOT / "tools" / "export_learned.py"), "--random-init", "--seed", "0",
                        "--only", "geometry", "colour", "--out", a.models], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    body = S.slim_body()
    rng = np.random.default_rng(0)
    image = rng.uniform(-1, 1, (1, 3, 512, 512)).astype(np.float32)
    pifu = PIFu(a.models, threads=a.threads, **({"chunk": a.chunk} if a.chunk else {}))
    pifu.encode(image)  # warm-up (first run allocates)
    pifu.encode(image)
    c = time.process_time()
    pifu.sessions["pifu_geometry_filter"].run(None, {"image": image})  # the geometry encoder alone
    encode_cpu = time.process_time() - c
    encode_s = pifu.timings["geometry_encode_s"]
    colour_encode_s = pifu.timings["colour_encode_s"]
    pifu.release_encoders()

    # bare query throughput, same session, same chunking
    probe = rng.uniform(-1, 1, (131072, 3)).astype(np.float32)
    pifu.occupancy(probe[:4096])
    t, c = time.perf_counter(), time.process_time()
    pifu.occupancy(probe)
    throughput = len(probe) / (time.perf_counter() - t)
    throughput_cpu = len(probe) / (time.process_time() - c)  # points per CPU-second

    net_time = 0.0

    def occupancy(points):
        nonlocal net_time
        t0 = time.perf_counter()
        pifu.occupancy(points)  # the real net's cost; its values are random-weight noise
        net_time += time.perf_counter() - t0
        return body.occupancy(points).astype(np.float32)

    t, c = time.perf_counter(), time.process_time()
    surf = surface.extract_surface(occupancy, a.resolution, a.start)
    geometry_s = time.perf_counter() - t
    geometry_cpu = time.process_time() - c
    st = surf.stats
    verts = rng.uniform(-0.8, 0.8, (100000, 3)).astype(np.float32)
    pifu.colour(verts[:4096])
    t, c = time.perf_counter(), time.process_time()
    pifu.colour(verts)
    colour_s = time.perf_counter() - t
    colour_cpu = time.process_time() - c
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    n = st["points_evaluated"]
    print(f"chunk {pifu.chunk} points")
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}, threads {a.threads}")
    print(f"resolution {a.resolution}^3 from {a.start}^3: {n} points evaluated = "
          f"{100 * st['fraction_of_dense']:.2f}% of the dense {st['dense_points']} (target <= 1.5%)")
    print(f"bare query throughput: {throughput:,.0f} points/s")
    print(f"occupancy: PIFu query {net_time:.2f} s (points/throughput = {n / throughput:.2f} s, "
          f"ratio {net_time / (n / throughput):.2f}, target <= 1.2); "
          f"whole evaluation incl. analytic field + bookkeeping {st['total_s']:.2f} s")
    print(f"image encoding: geometry {encode_s:.2f} s, colour {colour_encode_s:.2f} s; marching cubes + clean-up {st['marching_cubes_s']:.2f} s")
    print(f"geometry stage (encode + surface + mesh): {encode_s + geometry_s:.2f} s (target <= 5 s)")
    print(f"colour query, 100k vertices: {colour_s:.2f} s (target <= 3 s)")
    k = max(a.threads, 1)
    print(f"CPU time / {k} threads (the wall time an idle machine would show, when the shared one is busy): "
          f"throughput {throughput_cpu * k:,.0f} points/s; geometry encode {encode_cpu / k:.2f} s; "
          f"surface {geometry_cpu / k:.2f} s; geometry stage {(encode_cpu + geometry_cpu) / k:.2f} s; "
          f"colour 100k {colour_cpu / k:.2f} s")
    print(f"mesh: {len(surf.vertices)} vertices, {len(surf.faces)} faces; peak RSS {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()

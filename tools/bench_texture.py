"""Benchmark: the built-in path's texturing on one photo (prints numbers; target: texturing <= 5 s at 40,000 faces and
2048²).

    .venv/bin/python tools/bench_texture.py [--photo PHOTO] [--size 2048] [--faces 40000] [--subdivide] [--repeat 2]

The reconstruction is made once (not timed). Timed, best of ``--repeat``: colouring the surface from the photo
(``builtin_texture.texture_fitted_surface``: visibility rasters, face mesh, fill), and the shared texturing stage
(``texturing.texture_character``: decimation, UV atlas, the bake with the photo sampler over the vertex colours), with
the sampler's own share. ``--subdivide`` replaces the surface by one of about ``--faces`` faces that is not the body's
topology (every triangle split into four, then decimated, untimed): the texture works on a mesh the geometry stage
could produce, at the issue's face count. Wall time on a shared machine includes waiting for the CPU; CPU time is printed too.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)
core_package.install()


def subdivide(verts, faces):
    """Every triangle into four at its edges' midpoints (shared midpoints: the surface stays closed)."""
    f = np.asarray(faces, dtype=np.int64)
    n = len(verts)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    key, inv = np.unique(e[:, 0] * n + e[:, 1], return_inverse=True)
    mid = n + inv.reshape(3, -1).T                      # (F, 3): midpoints of edges 01, 12, 20
    pairs = np.stack([key // n, key % n], 1)
    v = np.concatenate([verts, 0.5 * (verts[pairs[:, 0]] + verts[pairs[:, 1]])])
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    m01, m12, m20 = mid[:, 0], mid[:, 1], mid[:, 2]
    nf = np.concatenate([np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1), np.stack([m20, m12, c], 1),
                         np.stack([m01, m12, m20], 1)])
    return v, nf


def best(fn, repeat):
    wall, cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        wall, cpu = min(wall, time.perf_counter() - w), min(cpu, time.process_time() - c)
    return out, wall, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photo")
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--faces", type=int, default=40000)
    ap.add_argument("--subdivide", action="store_true")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    from character_from_photo.inference import builtin_texture
    from character_from_photo.inference.builtin_path import character_from_builtin, reconstruct_builtin
    from character_from_photo.inference.person import detect_person
    from character_from_photo.inference.photo import load_photo
    from character_from_photo.texturing.character import texture_character

    path = args.photo
    if path is None:
        sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))
        from photo_fixture import render_photos
        path = os.path.join(render_photos(), "a_pose_average", "photo.png")
    photo = load_photo(path)
    person = detect_person(photo)
    rec = reconstruct_builtin(photo, person, {"texture": False})
    if args.subdivide:   # a surface of about --faces faces that is not the body's topology (made untimed)
        from character_from_photo.texturing.decimate import decimate
        v, f = subdivide(rec.verts, rec.faces)
        d = decimate(v, f, args.faces)
        rec.verts, rec.faces = d.verts, d.faces.astype(np.int64)
    print(f"{os.path.basename(path)}: surface {len(rec.verts)} vertices, {len(rec.faces)} faces; "
          f"texture {args.size}², target {args.faces} faces")
    tex, tw, tc = best(lambda: builtin_texture.texture_fitted_surface(rec.verts, rec.faces, photo.rgb, person,
                                                                     rec.fit, rec.model), args.repeat)
    print(f"  colour the surface from the photo: {tw:.2f} s wall, {tc:.2f} s CPU")
    rec.texture, rec.vertex_colors, rec.sampler = tex, tex.vertex_colors, tex.sampler
    ch, uw, uc = best(lambda: character_from_builtin(rec), 1)
    print(f"  (rig and un-pose, not texturing: {uw:.2f} s)")
    spent = []

    def timed_sampler(p, n, f):
        t = time.perf_counter()
        out = rec.texture_sampler(p, n, f)
        spent.append(time.perf_counter() - t)
        return out

    def stage():
        spent.clear()
        return texture_character(ch, texture_size=args.size, target_faces=args.faces, sampler=timed_sampler,
                                 sampler_verts=rec.texture_sampler_verts)

    out, sw, sc = best(stage, args.repeat)
    print(f"  decimate + UV atlas + bake ({len(out.faces)} faces): {sw:.2f} s wall, {sc:.2f} s CPU "
          f"(the photo sampler {sum(spent):.2f} s)")
    total = tw + sw
    print(f"  texturing: {total:.2f} s wall, {tc + sc:.2f} s CPU (target <= 5 s): {'OK' if total <= 5.0 else 'OVER'}")


if __name__ == "__main__":
    main()

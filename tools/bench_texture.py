"""Benchmark: the built-in path's texturing on one photo (prints numbers; target: texturing <= 5 s at 40,000 faces and
2048²).

    .venv/bin/python tools/bench_texture.py [--photo PHOTO] [--size 2048] [--faces 40000] [--subdivide] [--repeat 2]

The reconstruction is made once (not timed). Timed, best of ``--repeat``: colouring the surface from the photo
(``builtin_texture.texture_fitted_surface``: visibility rasters, face mesh, fill), and the shared texturing stage
(``texturing.texture_character``: decimation, UV atlas, the bake with the photo sampler over the fill per texel), with
the sampler's and the fill's own shares. ``--subdivide`` splits triangles spread over the surface and its rigged character at their centroids (untimed)
until they have ``--faces`` faces: the texture works on a mesh that is not the body's topology, at the issue's face
count. Wall time on a shared machine includes waiting for the CPU; CPU time is printed too.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)
core_package.install()


def split_faces(faces, n_verts, target_faces):
    """Faces spread over the mesh split in three at their centroids until it has ``target_faces`` faces (no
    T-junctions: the surface stays closed): the new faces (F', 3), and for each new vertex its face's corners."""
    f = np.asarray(faces, dtype=np.int64)
    k = max(0, min(len(f), (int(target_faces) - len(f)) // 2))
    pick = np.linspace(0, len(f) - 1, k).astype(np.int64) if k else np.zeros(0, np.int64)
    c = n_verts + np.arange(k)
    a, b, d = f[pick, 0], f[pick, 1], f[pick, 2]
    keep = np.ones(len(f), bool)
    keep[pick] = False
    nf = np.concatenate([f[keep], np.stack([a, b, c], 1), np.stack([b, d, c], 1), np.stack([d, a, c], 1)])
    return nf, f[pick]


def split_character(ch, faces, corners):
    """The rigged character on the split faces: a centroid takes the mean of its face's corners (position, colour)
    and their blended skin weights."""
    from dataclasses import replace
    from character_from_photo.texturing.decimate import blend_sparse_weights

    bary = np.full((len(corners), 3), 1.0 / 3.0)
    si, sw = blend_sparse_weights(np.asarray(ch.skin_indices)[corners], np.asarray(ch.skin_weights)[corners], bary,
                                  np.asarray(ch.skin_indices).shape[1])
    vc = np.asarray(ch.vertex_colors)
    return replace(ch, rest_verts=np.concatenate([ch.rest_verts, ch.rest_verts[corners].mean(axis=1)]),
                   faces=faces.astype(np.int32), skin_indices=np.concatenate([ch.skin_indices, si]),
                   skin_weights=np.concatenate([ch.skin_weights, sw]),
                   vertex_colors=np.concatenate([vc, vc[corners].mean(axis=1)]).astype(vc.dtype))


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
    from character_from_photo.texturing.photo import texture as builtin_texture
    from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo
    from character_from_photo.texturing.character import texture_character

    path = args.photo
    if path is None:
        sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))
        from photo_fixture import render_photos
        path = os.path.join(render_photos(), "a_pose_average", "photo.png")
    photo = load_photo(path)
    person = detect_person(photo)
    rec = reconstruct_builtin(photo, person, {"texture": False})
    nb0, body_faces = len(rec.verts), rec.faces
    if args.subdivide:   # a surface of --faces faces that is not the body's topology (the character follows below)
        rec.faces, corners = split_faces(rec.faces, nb0, args.faces)
        rec.verts = np.concatenate([rec.verts, rec.verts[corners].mean(axis=1)])
    print(f"{os.path.basename(path)}: surface {len(rec.verts)} vertices, {len(rec.faces)} faces; "
          f"texture {args.size}², target {args.faces} faces")
    tex, tw, tc = best(lambda: builtin_texture.texture_fitted_surface(rec.verts, rec.faces, photo.rgb, person,
                                                                     rec.fit, rec.model), args.repeat)
    print(f"  colour the surface from the photo: {tw:.2f} s wall, {tc:.2f} s CPU")
    rec.texture, rec.vertex_colors, rec.sampler = tex, tex.vertex_colors, tex.sampler
    if args.subdivide:   # the rig needs the body's topology: rigged on it, then split like the surface
        from dataclasses import replace
        body = replace(rec, verts=rec.verts[:nb0], faces=body_faces, vertex_colors=tex.vertex_colors[:nb0])
        ch, uw, uc = best(lambda: split_character(character_from_builtin(body), rec.faces, corners), 1)
    else:
        ch, uw, uc = best(lambda: character_from_builtin(rec), 1)
    print(f"  (rig and un-pose, not texturing: {uw:.2f} s)")
    spent, under_spent = [], []

    class TimedSampler:   # the product's sampler, its calls timed (the photo, and the fill per texel under it)
        def __call__(self, p, n, f):
            t = time.perf_counter()
            out = rec.texture_sampler(p, n, f)
            spent.append(time.perf_counter() - t)
            return out

        def under(self, character, decimated):
            t = time.perf_counter()
            fn = rec.texture_sampler.under(character, decimated)
            under_spent.append(time.perf_counter() - t)
            if fn is None:
                return None

            def timed(face, bary):
                t = time.perf_counter()
                out = fn(face, bary)
                under_spent.append(time.perf_counter() - t)
                return out
            return timed
    timed_sampler = TimedSampler()

    def stage():
        spent.clear()
        under_spent.clear()
        return texture_character(ch, texture_size=args.size, target_faces=args.faces, sampler=timed_sampler,
                                 sampler_verts=rec.texture_sampler_verts)

    out, sw, sc = best(stage, args.repeat)
    print(f"  decimate + UV atlas + bake ({len(out.faces)} faces): {sw:.2f} s wall, {sc:.2f} s CPU "
          f"(the photo sampler {sum(spent):.2f} s, the fill under it {sum(under_spent):.2f} s)")
    total = tw + sw
    print(f"  texturing: {total:.2f} s wall, {tc + sc:.2f} s CPU (target <= 5 s): {'OK' if total <= 5.0 else 'OVER'}")


if __name__ == "__main__":
    main()

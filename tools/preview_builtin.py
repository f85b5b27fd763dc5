"""Side-by-side pictures of the built-in reconstruction for people to look at: photo | character seen from the
photo camera | character from behind | character from the side (shaded, coloured with the texel sampler).

Run:  .venv/bin/python tools/preview_builtin.py [--out build/preview_builtin] [--photos PHOTO ...]

Without ``--photos`` it uses the test fixture's rendered photos (``tests/fixtures/photo_fixture.py``; renders them
with Blender in a subprocess when they are not cached). Writes ``<out>/<name>.png`` and prints the fit's numbers.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)


def _package_alias():
    core_package.install()


def render_view(verts, faces, colour_fn, camera, H, W, background=(0.25, 0.25, 0.28)):
    """Shaded numpy render of a mesh (camera frame) coloured by ``colour_fn(positions, normals)``."""
    from character_from_photo.geometry.camera import project
    from character_from_photo.geometry.raster import rasterize
    from character_from_photo.inference.builtin.surface import vertex_normals

    uv, z = project(verts, camera)
    fid, bary, _ = rasterize(uv, z, faces, H, W)
    img = np.empty((H, W, 3))
    img[:] = background
    cov = fid >= 0
    if cov.any():
        N = vertex_normals(verts, faces)
        f = faces[fid[cov]]
        b = bary[cov].astype(np.float64)
        pos = np.einsum("nk,nkc->nc", b, verts[f])
        nrm = np.einsum("nk,nkc->nc", b, N[f])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        col = colour_fn(pos, nrm)
        view = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
        shade = 0.75 + 0.25 * np.clip(np.einsum("nc,nc->n", nrm, view), 0, 1)
        img[cov] = col * shade[:, None]
    return img, cov


def turned(verts, centre, angle):
    """Vertices turned by ``angle`` radians about the vertical axis through ``centre``."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (verts - centre) @ R.T + centre


def turned_sampler(sampler, centre, angle):
    """Sampler for the turned mesh: turn points back into the photo-pose frame before sampling."""
    c, s = np.cos(-angle), np.sin(-angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return lambda p, n: sampler((p - centre) @ R.T + centre, n @ R.T, None)


def preview(photo_path, out_path, verbose=True):
    _package_alias()
    from PIL import Image
    from character_from_photo.inference.builtin.path import reconstruct_builtin
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo

    photo = load_photo(photo_path)
    t0 = time.perf_counter()
    person = detect_person(photo)
    t1 = time.perf_counter()
    rec = reconstruct_builtin(photo, person)
    t2 = time.perf_counter()
    H, W = photo.rgb.shape[:2]
    cam = rec.camera
    front, _ = render_view(rec.verts, rec.faces, lambda p, n: rec.sampler(p, n, None), cam, H, W)
    centre = rec.fit.joints[0]
    panels = [photo.rgb, front]
    for angle in (np.pi, np.pi / 2):
        v = turned(rec.verts, centre, angle)
        img, _ = render_view(v, rec.faces, turned_sampler(rec.sampler, centre, angle), cam, H, W)
        panels.append(img)
    strip = np.concatenate(panels, axis=1)
    Image.fromarray(np.clip(strip * 255 + 0.5, 0, 255).astype(np.uint8)).save(out_path)
    if verbose:
        n = rec.numbers
        print(f"{os.path.basename(out_path)}: person {t1 - t0:.2f} s, reconstruction {t2 - t1:.2f} s, "
              f"2D error {n['reproj_pct']:.2f}% of height, silhouette IoU {n['silhouette_iou']:.3f} "
              f"(body alone {n['body_iou']:.3f}), seen {n['seen_fraction']:.2f}"
              + (f"; warnings: {rec.warnings}" if rec.warnings else ""))
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "build", "preview_builtin"))
    ap.add_argument("--photos", nargs="*")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    photos = args.photos
    names = None
    if not photos:
        sys.path.insert(0, os.path.join(ROOT, "tests", "fixtures"))
        import photo_fixture

        items = photo_fixture.load_photos(photo_fixture.render_photos())
        photos = [it["photo"] for it in items]
        names = [it["name"] for it in items]
    for i, p in enumerate(photos):
        name = names[i] if names else os.path.splitext(os.path.basename(p))[0]
        preview(p, os.path.join(args.out, f"{name}.png"))
    print(f"wrote {len(photos)} preview(s) to {args.out}")


if __name__ == "__main__":
    main()

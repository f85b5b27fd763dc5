"""The one triangle rasteriser (vectorised numpy), and the mask arithmetic around it.

Coordinates are pixels, x to the right and y down; pixel (r, c) has its centre at (c + .5, r + .5) (photo pixels
from ``camera.project``, or UVs scaled to texels by the bake). Each triangle gets its barycentric planes
(``b_k = A_k x + B_k y + C_k``); for every (triangle, pixel row) the run of pixel centres inside the triangle is
found analytically from those planes and expanded with ``np.repeat``, so no Python loop runs over pixels, rows or
triangles, and only covered pixels are ever enumerated. Two uses of the same scan:

- :func:`face_map`: which triangle covers each texel, the later triangle winning on a shared edge (the bake's
  UV layout: no depth, one int32 per texel);
- :func:`rasterize`: a z-buffer (nearest triangle, its barycentrics and depth) or the bare coverage (the built-in
  path's silhouettes, visibility and self-check).
"""

import numpy as np

from .camera import project

ZBUFFER_EDGE_EPS = 1e-9   # barycentric slack of the z-buffer's inside test (a centre on an edge is inside)


def barycentric_planes(px, py):
    """Per-triangle planes (A, B, C, each F×3) with ``b_k(x, y) = A_k x + B_k y + C_k``, and the non-degenerate
    triangles (F,), from corner pixel coordinates ``px``, ``py`` (F×3)."""
    x0, x1, x2 = px[:, 0], px[:, 1], px[:, 2]
    y0, y1, y2 = py[:, 0], py[:, 1], py[:, 2]
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    ok = np.isfinite(area2) & (np.abs(area2) > 1e-12)
    inv = np.zeros_like(area2)
    inv[ok] = 1.0 / area2[ok]
    # corner k's weight is the edge function of the opposite edge, normalised by the area
    A = np.stack([(y1 - y2), (y2 - y0), (y0 - y1)], axis=1) * inv[:, None]
    B = np.stack([(x2 - x1), (x0 - x2), (x1 - x0)], axis=1) * inv[:, None]
    C = np.stack([(x1 * y2 - x2 * y1), (x2 * y0 - x0 * y2), (x0 * y1 - x1 * y0)], axis=1) * inv[:, None]
    return A, B, C, ok


def scan(px, py, planes, h, w, eps, row_budget, progress=None):
    """Yield (flat pixel indices, triangle indices) of the pixel centres inside each triangle (every barycentric
    ≥ -eps), in triangle order, about ``row_budget`` (triangle, row) runs at a time. ``progress(done_fraction)``
    is called after each batch."""
    A, B, C, ok = planes
    cmin = np.clip(np.ceil(px.min(axis=1) - 0.5), 0, w - 1).astype(np.int64)
    cmax = np.clip(np.floor(px.max(axis=1) - 0.5), -1, w - 1).astype(np.int64)
    rmin = np.clip(np.ceil(py.min(axis=1) - 0.5), 0, h - 1).astype(np.int64)
    rmax = np.clip(np.floor(py.max(axis=1) - 0.5), -1, h - 1).astype(np.int64)
    bw = np.maximum(cmax - cmin + 1, 0)
    bh = np.maximum(rmax - rmin + 1, 0)
    bh = np.where(ok & (bw > 0), bh, 0)
    tris = np.flatnonzero(bh > 0)
    hsum = np.cumsum(bh[tris])
    n_rows_total = int(hsum[-1]) if len(hsum) else 0
    start = done = 0
    while start < len(tris):
        end = max(int(np.searchsorted(hsum, done + row_budget, side="right")), start + 1)
        t = tris[start:end]
        cnt = bh[t]
        rep = np.repeat(np.arange(len(t)), cnt)
        offs = np.cumsum(cnt) - cnt
        rr = rmin[t][rep] + (np.arange(int(cnt.sum()), dtype=np.int64) - offs[rep])
        tf = t[rep]
        a_ = A[tf]                                           # (S, 3) slopes in x
        k_ = B[tf] * (rr + 0.5)[:, None] + C[tf] + eps       # (S, 3) offsets: b_k + eps = a x + k >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -k_ / a_
        lo = np.max(np.where(a_ > 0, bound, -np.inf), axis=1)
        hi = np.min(np.where(a_ < 0, bound, np.inf), axis=1)
        never = np.any((a_ == 0) & (k_ < 0), axis=1)
        c_lo = np.maximum(np.ceil(np.maximum(lo, -1.0) - 0.5), cmin[tf])
        c_hi = np.minimum(np.floor(np.minimum(hi, w + 1.0) - 0.5), cmax[tf])
        span = np.where(never, 0, np.maximum(c_hi - c_lo + 1, 0)).astype(np.int64)
        nz = span > 0
        span, first, tf = span[nz], rr[nz] * w + c_lo[nz].astype(np.int64), tf[nz]
        rep2 = np.repeat(np.arange(len(span)), span)
        step = np.arange(int(span.sum()), dtype=np.int64) - (np.cumsum(span) - span)[rep2]
        done = int(hsum[end - 1])
        start = end
        yield first[rep2] + step, tf[rep2]
        if progress is not None:
            progress(done / max(n_rows_total, 1))


def face_map(px, py, h, w, eps, row_budget, planes=None, progress=None):
    """h×w int32 map of the triangle covering each pixel centre (-1: none); on a shared edge the later triangle
    wins. ``planes`` from :func:`barycentric_planes` when the caller already has them."""
    planes = barycentric_planes(px, py) if planes is None else planes
    out = np.full(h * w, -1, dtype=np.int32)
    for pix, tri in scan(px, py, planes, h, w, eps, row_budget, progress):
        out[pix] = tri                                       # in order: the later triangle wins
    return out.reshape(h, w)


def rasterize(uv, depth, faces, height, width, chunk=1_500_000, coverage_only=False):
    """Z-buffer raster of a triangle mesh with corners at pixel coordinates ``uv`` (V×2) and depths ``depth`` (V,)
    in front of the camera; triangles with a corner at depth ≤ 0 are left out.

    Returns (face_id H×W int32 with -1 = empty, bary H×W×3 float32, zbuf H×W float32 with inf = empty), or only
    the H×W bool coverage with ``coverage_only``. ``chunk`` bounds the pixels resolved at once.
    """
    uv = np.asarray(uv, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = uv[faces]                                  # F×3×2
    tz = np.asarray(depth, dtype=np.float64)[faces]  # F×3
    px, py = tri[:, :, 0], tri[:, :, 1]
    A, B, C, ok = barycentric_planes(px, py)
    ok &= np.all(tz > 0, axis=1)
    if coverage_only:
        cover = np.zeros(height * width, bool)
    best_key = np.full(height * width, np.inf)
    best_face = np.full(height * width, -1, np.int64)
    best_b = np.zeros((height * width, 3))
    for pix, F in scan(px, py, (A, B, C, ok), height, width, ZBUFFER_EDGE_EPS, max(chunk // 16, 1)):
        if len(pix) == 0:  # a batch of triangles that covers no pixel centre (all thin or off the photo)
            continue
        if coverage_only:
            cover[pix] = True
            continue
        x = (pix % width).astype(np.float64) + 0.5
        y = (pix // width).astype(np.float64) + 0.5
        bb = A[F] * x[:, None] + B[F] * y[:, None] + C[F]
        z = np.einsum("nk,nk->n", bb, tz[F])
        # one integer sort on (pixel, quantised depth): the first entry per pixel is the nearest
        zmin, zmax = z.min(), z.max()
        zq = ((z - zmin) * ((2**31 - 2) / max(zmax - zmin, 1e-12))).astype(np.int64)
        order = np.argsort((pix << 31) | zq, kind="stable")
        pix, z, F, bb = pix[order], z[order], F[order], bb[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, z, F, bb = pix[first], z[first], F[first], bb[first]
        better = z < best_key[pix]
        pix = pix[better]
        best_key[pix] = z[better]
        best_face[pix] = F[better]
        best_b[pix] = bb[better]
    if coverage_only:
        return cover.reshape(height, width)
    return (best_face.reshape(height, width).astype(np.int32), best_b.reshape(height, width, 3).astype(np.float32),
            best_key.reshape(height, width).astype(np.float32))


def silhouette(verts, faces, camera, scale=1.0):
    """Boolean silhouette of camera-frame ``verts`` at ``scale`` × the photo's resolution."""
    H = max(1, int(round(camera["height"] * scale)))
    W = max(1, int(round(camera["width"] * scale)))
    uv, z = project(verts, camera)
    return rasterize(uv * np.array([W / camera["width"], H / camera["height"]]), z, faces, H, W, coverage_only=True)


def iou(a, b):
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0


def person_height_px(mask, landmarks2d=None):
    """Height of the mask's rows in pixels (the landmarks' extent when the mask is empty)."""
    ys = np.nonzero(mask.any(axis=1))[0]
    if len(ys):
        return float(ys[-1] + 1 - ys[0])
    return float(np.ptp(landmarks2d[:, 1])) if landmarks2d is not None else 1.0

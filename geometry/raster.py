"""Rasterising meshes into masks and z-buffers (vectorised numpy), and the mask arithmetic around it: the
built-in path's silhouettes, visibility and IoU scores.

Pixel (r, c) has its centre at (c + .5, r + .5); coordinates are photo pixels from ``camera.project``.
"""

import numpy as np

from .camera import project


def rasterize(uv, depth, faces, height, width, chunk=1_500_000, coverage_only=False):
    """Z-buffer raster of a triangle mesh (vectorised). Pixel (r, c) has its centre at (c + .5, r + .5).

    Returns (face_id H×W int32 with -1 = empty, bary H×W×3 float32, zbuf H×W float32 with inf = empty), or only
    the H×W bool coverage with ``coverage_only``.
    """
    uv = np.asarray(uv, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    tri = uv[faces]                                  # F×3×2
    tz = np.asarray(depth, dtype=np.float64)[faces]  # F×3
    lo = np.floor(tri.min(axis=1) - 0.5).astype(np.int64) + 1
    hi = np.floor(tri.max(axis=1) - 0.5).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi[:, 0] = np.minimum(hi[:, 0], width - 1)
    hi[:, 1] = np.minimum(hi[:, 1], height - 1)
    nx = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
    ny = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = (np.abs(area) > 1e-12) & (nx > 0) & (ny > 0) & np.all(tz > 0, axis=1)
    fid_all = np.nonzero(ok)[0]
    counts = (nx * ny)[fid_all]
    if coverage_only:
        cover = np.zeros(height * width, bool)
    best_key = np.full(height * width, np.inf)
    best_face = np.full(height * width, -1, np.int64)
    best_b = np.zeros((height * width, 3))
    # chunks of faces so the candidate list stays bounded
    csum = np.cumsum(counts)
    starts = np.searchsorted(csum, np.arange(0, csum[-1] if len(csum) else 0, chunk), side="right")
    bounds = list(starts) + [len(fid_all)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b <= a:
            continue
        fid = fid_all[a:b]
        cnt = counts[a:b]
        f_rep = np.repeat(np.arange(len(fid)), cnt)
        off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        F = fid[f_rep]
        nxr = nx[F]
        cc = lo[F, 0] + off % nxr
        rr = lo[F, 1] + off // nxr
        px = cc + 0.5 - tri[F, 0, 0]
        py = rr + 0.5 - tri[F, 0, 1]
        inv = 1.0 / area[F]
        b1 = (px * e2[F, 1] - py * e2[F, 0]) * inv
        b2 = (e1[F, 0] * py - e1[F, 1] * px) * inv
        b0 = 1.0 - b1 - b2
        eps = -1e-9
        inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
        if coverage_only:
            cover[rr[inside] * width + cc[inside]] = True
            continue
        F, rr, cc, b0, b1, b2 = F[inside], rr[inside], cc[inside], b0[inside], b1[inside], b2[inside]
        z = b0 * tz[F, 0] + b1 * tz[F, 1] + b2 * tz[F, 2]
        pix = rr * width + cc
        # one integer sort on (pixel, quantised depth): the first entry per pixel is the nearest
        zmin, zmax = z.min(), z.max()
        zq = ((z - zmin) * ((2**31 - 2) / max(zmax - zmin, 1e-12))).astype(np.int64)
        order = np.argsort((pix << 31) | zq, kind="stable")
        pix, z, F = pix[order], z[order], F[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        sel = order[first]
        pix, z, F = pix[first], z[first], F[first]
        better = z < best_key[pix]
        pix, z, F, sel = pix[better], z[better], F[better], sel[better]
        best_key[pix] = z
        best_face[pix] = F
        bb = np.stack([b0, b1, b2], axis=1)
        best_b[pix] = bb[sel]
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


def downscale_mask(mask, H, W):
    """Area-average a boolean mask to H×W (nearest-box), thresholded at 1/2."""
    mh, mw = mask.shape
    if (mh, mw) == (H, W):
        return mask.astype(bool)
    # sample a 2×2 pattern of points inside each target pixel
    acc = np.zeros((H, W))
    for dy in (-0.25, 0.25):
        for dx in (-0.25, 0.25):
            yy = np.clip(((np.arange(H) + 0.5 + dy) * mh / H).astype(np.int64), 0, mh - 1)
            xx = np.clip(((np.arange(W) + 0.5 + dx) * mw / W).astype(np.int64), 0, mw - 1)
            acc += mask[yy][:, xx]
    return acc >= 2


def person_height_px(mask, landmarks2d=None):
    """Height of the mask's rows in pixels (the landmarks' extent when the mask is empty)."""
    ys = np.nonzero(mask.any(axis=1))[0]
    if len(ys):
        return float(ys[-1] + 1 - ys[0])
    return float(np.ptp(landmarks2d[:, 1])) if landmarks2d is not None else 1.0

"""Bake colours into a UV texture: rasterise the UV triangles, interpolate, fill the gutter.

Image convention: an (H, W, 4) uint8 array, sRGB-encoded RGB and alpha 255, **row 0 = top** (v = 1), as PNG
files and PIL store images. Texel (row r, column c) has its centre at u = (c + 0.5) / W, v = 1 - (r + 0.5) / H;
a texel belongs to a triangle when its centre lies inside it or on its edge (the edge test is inclusive, so no
texel along a shared edge is lost).

Colour space: colours come in as sRGB in [0, 1] and are interpolated across each triangle in *linear* light,
then encoded back to sRGB bytes. That is what Cycles does when it bakes a byte colour attribute through an
Emission shader into an sRGB image (the attribute is decoded to linear at the corners and interpolated), so
our bake and Blender's agree; for smooth colour fields the difference from sRGB interpolation is tiny anyway.

Gutter: every texel that no triangle covers takes the colour of the nearest covered texel (an exact Euclidean
distance transform), so the whole image is filled and bilinear / mip-mapped lookups near a chart edge read
that chart's own colours. With the atlas packed so charts are ``2 * g`` texels apart (``uv_atlas``), each chart
keeps a clean gutter of at least ``g`` texels before the neighbour's region begins.

The rasteriser is vectorised scanline conversion: triangles are processed in batches; for every
(triangle, texel row) pair the run of texel centres that passes the three edge tests is found analytically,
and the runs are expanded with ``np.repeat``. No Python loop runs over texels, rows or triangles.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import InputError
from ..rigging.mesh import vertex_normals
from .colour import linear_to_srgb8, srgb_to_linear

VALID_SIZES = (256, 512, 1024, 2048, 4096)
_BATCH_TEXELS = 1 << 21
_EDGE_EPS = 1e-6


@dataclass
class Texels:
    """The covered texels of a UV layout: row/column, the triangle each lies in and its barycentrics."""
    rows: np.ndarray   # (N,) int32
    cols: np.ndarray   # (N,) int32
    face: np.ndarray   # (N,) int32
    bary: np.ndarray   # (N, 3) float32, weights of the triangle's corners 0, 1, 2
    size: tuple        # (H, W)


@dataclass
class BakeResult:
    image: np.ndarray      # (H, W, 4) uint8 sRGB, row 0 = top
    coverage: np.ndarray   # (H, W) bool, texel centre inside some UV triangle
    face_map: np.ndarray   # (H, W) int32, triangle covering the texel, -1 for gutter texels
    texels: Texels


def _report(progress, frac, stage):
    if progress is not None:
        progress(float(frac), stage)


def _size_hw(size):
    if np.isscalar(size):
        h = w = int(size)
    else:
        h, w = (int(s) for s in size)
    if h < 1 or w < 1 or h > 16384 or w > 16384:
        raise InputError(f"Texture size {size} is not usable; choose one of {VALID_SIZES}.")
    return h, w


def rasterize(loop_uvs, size, progress=None):
    """Texels whose centres lie in the UV triangles ``loop_uvs`` (F, 3, 2). Returns ``Texels``.

    A texel on an edge shared by two triangles is listed once, for one of them.
    """
    uv = np.asarray(loop_uvs, dtype=np.float64)
    if uv.ndim != 3 or uv.shape[1:] != (3, 2):
        raise InputError(f"UVs must be given per face corner as (F, 3, 2), got {uv.shape}.")
    h, w = _size_hw(size)
    # pixel space: x to the right, y down; texel centres at integer + 0.5
    px = uv[:, :, 0] * w
    py = (1.0 - uv[:, :, 1]) * h
    x0, x1, x2 = px[:, 0], px[:, 1], px[:, 2]
    y0, y1, y2 = py[:, 0], py[:, 1], py[:, 2]
    area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    ok = np.isfinite(area2) & (np.abs(area2) > 1e-12)
    cmin = np.clip(np.ceil(px.min(axis=1) - 0.5), 0, w - 1).astype(np.int64)
    cmax = np.clip(np.floor(px.max(axis=1) - 0.5), -1, w - 1).astype(np.int64)
    rmin = np.clip(np.ceil(py.min(axis=1) - 0.5), 0, h - 1).astype(np.int64)
    rmax = np.clip(np.floor(py.max(axis=1) - 0.5), -1, h - 1).astype(np.int64)
    bw = np.maximum(cmax - cmin + 1, 0)
    bh = np.maximum(rmax - rmin + 1, 0)
    bh = np.where(ok & (bw > 0), bh, 0)
    tris = np.flatnonzero(bh > 0)
    inv = np.zeros_like(area2)
    inv[ok] = 1.0 / area2[ok]
    # barycentric weight of corner k at (x, y):  b_k = A_k x + B_k y + C_k (edge function of the opposite edge)
    A = np.stack([(y1 - y2), (y2 - y0), (y0 - y1)], axis=1) * inv[:, None]
    B = np.stack([(x2 - x1), (x0 - x2), (x1 - x0)], axis=1) * inv[:, None]
    C = np.stack([(x1 * y2 - x2 * y1), (x2 * y0 - x0 * y2), (x0 * y1 - x1 * y0)], axis=1) * inv[:, None]

    # scanline expansion: for each (triangle, texel row) the columns whose centres pass all three edge tests
    # form one interval, found analytically from the linear barycentric functions of x on that row.
    out_r, out_c, out_f, out_b = [], [], [], []
    hsum = np.cumsum(bh[tris])
    n_rows_total = int(hsum[-1]) if len(hsum) else 0
    row_budget = max(_BATCH_TEXELS // 16, 1)
    start = 0
    done = 0
    while start < len(tris):
        end = int(np.searchsorted(hsum, done + row_budget, side="right"))
        end = max(end, start + 1)
        t = tris[start:end]
        cnt = bh[t]
        rep = np.repeat(np.arange(len(t)), cnt)
        offs = np.cumsum(cnt) - cnt
        rr = rmin[t][rep] + (np.arange(int(cnt.sum()), dtype=np.int64) - offs[rep])
        tf = t[rep]
        yc = rr + 0.5
        a_ = A[tf]                                   # (S, 3) slopes in x
        k_ = B[tf] * yc[:, None] + C[tf] + _EDGE_EPS  # (S, 3) offsets: b_k + eps = a x + k >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = -k_ / a_
        lo = np.max(np.where(a_ > 0, bound, -np.inf), axis=1)
        hi = np.min(np.where(a_ < 0, bound, np.inf), axis=1)
        never = np.any((a_ == 0) & (k_ < 0), axis=1)
        c_lo = np.maximum(np.ceil(np.maximum(lo, -1.0) - 0.5), cmin[tf])
        c_hi = np.minimum(np.floor(np.minimum(hi, w + 1.0) - 0.5), cmax[tf])
        span = np.where(never, 0, np.maximum(c_hi - c_lo + 1, 0)).astype(np.int64)
        nz = span > 0
        span, c_lo, rr, tf = span[nz], c_lo[nz], rr[nz], tf[nz]
        # barycentrics at the first texel of each run, then stepped by the x-slope along the run
        b_start = (a_[nz] * (c_lo + 0.5)[:, None] + (k_[nz] - _EDGE_EPS)).astype(np.float32)
        a32 = a_[nz].astype(np.float32)
        rep2 = np.repeat(np.arange(len(span), dtype=np.int32), span)
        offs2 = (np.cumsum(span) - span).astype(np.int32)
        step = np.arange(int(span.sum()), dtype=np.int32) - offs2[rep2]
        cc = c_lo.astype(np.int32)[rep2] + step
        rr2 = rr.astype(np.int32)[rep2]
        tf2 = tf.astype(np.int32)[rep2]
        bb = b_start[rep2] + a32[rep2] * step[:, None].astype(np.float32)
        np.clip(bb, 0.0, 1.0, out=bb)
        bb /= np.maximum(bb.sum(axis=1, keepdims=True), np.float32(1e-12))
        out_r.append(rr2)
        out_c.append(cc)
        out_f.append(tf2)
        out_b.append(bb)
        done = int(hsum[end - 1])
        start = end
        _report(progress, 0.5 * done / max(n_rows_total, 1), "Rasterising UVs")
    if out_r:
        rows, cols = np.concatenate(out_r), np.concatenate(out_c)
        face, bary = np.concatenate(out_f), np.concatenate(out_b)
    else:
        rows = cols = face = np.zeros(0, dtype=np.int32)
        bary = np.zeros((0, 3), dtype=np.float32)
    # one entry per texel (edge texels are found by both neighbours): the entry that wins the scatter
    key = rows.astype(np.int64) * w + cols
    winner = np.empty(h * w, dtype=np.int32)
    order = np.arange(len(key), dtype=np.int32)
    winner[key] = order
    keep = np.flatnonzero(winner[key] == order)
    return Texels(rows=rows[keep], cols=cols[keep], face=face[keep], bary=bary[keep], size=(h, w))


def fill_gutter(rgba, coverage):
    """Give every uncovered texel the value of the nearest covered texel (in place). Returns ``rgba``."""
    if coverage.all() or not coverage.any():
        return rgba
    h, w = coverage.shape
    ir, ic = ndimage.distance_transform_edt(~coverage, return_distances=False, return_indices=True)
    src = ir.reshape(-1).astype(np.int64) * w + ic.reshape(-1)
    flat = rgba.reshape(h * w, -1)
    flat[:] = flat[src]  # covered texels are their own nearest: unchanged
    return rgba


def _finish(texels, linear_rgb, alpha=None, progress=None):
    h, w = texels.size
    img = np.zeros((h, w, 4), dtype=np.uint8)
    img[texels.rows, texels.cols, :3] = linear_to_srgb8(linear_rgb)
    img[texels.rows, texels.cols, 3] = 255 if alpha is None else np.round(np.clip(alpha, 0, 1) * 255.0)
    coverage = np.zeros((h, w), dtype=bool)
    coverage[texels.rows, texels.cols] = True
    face_map = np.full((h, w), -1, dtype=np.int32)
    face_map[texels.rows, texels.cols] = texels.face
    _report(progress, 0.85, "Filling texture gutter")
    fill_gutter(img, coverage)
    _report(progress, 1.0, "Baked texture")
    return BakeResult(image=img, coverage=coverage, face_map=face_map, texels=texels)


def bake_vertex_colors(loop_uvs, faces, vertex_colors, size=2048, progress=None, texels=None):
    """Bake per-vertex (V, 3) or per-corner (F, 3, 3) sRGB colours in [0, 1] into a texture.

    ``faces`` (F, 3) index the vertex colours. Returns a ``BakeResult`` (image row 0 = top).
    """
    faces = np.asarray(faces, dtype=np.int64)
    col = np.asarray(vertex_colors, dtype=np.float64)
    if col.ndim == 3:
        if col.shape[:2] != faces.shape or col.shape[2] < 3:
            raise InputError(f"Corner colours must be (F, 3, 3), got {col.shape}.")
        corner = srgb_to_linear(col[:, :, :3])
    else:
        if col.ndim != 2 or col.shape[1] < 3 or (faces.size and faces.max() >= len(col)):
            raise InputError(f"Vertex colours must be (V, 3) for the mesh's vertices, got {col.shape}.")
        corner = srgb_to_linear(col[:, :3])[faces]
    if texels is None:
        texels = rasterize(loop_uvs, size, progress)
    _report(progress, 0.6, "Interpolating colours")
    lin = _interpolate(texels, corner.astype(np.float32))
    return _finish(texels, lin, progress=progress)


def _interpolate(texels, corner_values):
    """Barycentric interpolation of per-corner values (F, 3, C) at the texels: (N, C) float32."""
    flat = corner_values.reshape(-1, corner_values.shape[-1])
    base = texels.face.astype(np.int64) * 3
    out = flat[base] * texels.bary[:, 0:1]
    out += flat[base + 1] * texels.bary[:, 1:2]
    out += flat[base + 2] * texels.bary[:, 2:3]
    return out


def texel_surface(texels, verts, faces, normals=None):
    """3D position and unit normal of every covered texel (barycentric on the mesh), both (N, 3)."""
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if normals is None:
        normals = vertex_normals(verts, faces)
    corner = faces[texels.face]
    b = texels.bary.astype(np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    # corner by corner (an einsum over (N, 3, 3) gathers is several times slower at millions of texels)
    pos = b[:, 0:1] * verts[corner[:, 0]]
    nrm = b[:, 0:1] * normals[corner[:, 0]]
    for k in (1, 2):
        pos += b[:, k:k + 1] * verts[corner[:, k]]
        nrm += b[:, k:k + 1] * normals[corner[:, k]]
    nrm /= np.maximum(np.sqrt(np.einsum("nc,nc->n", nrm, nrm))[:, None], 1e-30)
    return pos, nrm


def bake_sampler(loop_uvs, faces, verts, sampler, size=2048, normals=None, progress=None, chunk=1 << 18,
                 texels=None, under=None):
    """Bake colours given by ``sampler(positions (N, 3), normals (N, 3), face_index (N,))`` per texel.

    The sampler returns sRGB colours in [0, 1], (N, 3), or (N, 4) with a fourth channel: the image's alpha, or, when
    ``under`` (per-vertex (V, 3) sRGB colours of the mesh) is given, the weight of the sampled colour over those
    vertex colours interpolated at the texel (in linear light; the image is then opaque). It is called in chunks of
    at most ``chunk`` texels; positions and normals are barycentric on the mesh (normals from the vertex
    normals, renormalised). ``verts`` may be any placement of the same topology — e.g. the mesh posed as
    in the photo, so the sampler can project positions straight into the photo — the UVs only depend on
    the faces. Returns a ``BakeResult``.
    """
    if texels is None:
        texels = rasterize(loop_uvs, size, progress)
    pos, nrm = texel_surface(texels, verts, faces, normals)
    n = len(pos)
    lin = np.zeros((n, 3))
    alpha = None
    base = None
    if under is not None:
        col = np.asarray(under, dtype=np.float64)
        if col.ndim != 2 or col.shape[1] < 3 or len(col) != len(verts):
            raise InputError(f"Vertex colours under the sampler must be (V, 3) for the mesh, got {col.shape}.")
        base = _interpolate(texels, srgb_to_linear(col[:, :3])[np.asarray(faces, dtype=np.int64)].astype(np.float32))
    for s in range(0, n, chunk):
        out = np.asarray(sampler(pos[s:s + chunk], nrm[s:s + chunk], texels.face[s:s + chunk]), dtype=np.float64)
        if out.ndim != 2 or out.shape[0] != min(chunk, n - s) or out.shape[1] not in (3, 4):
            raise InputError(f"The colour sampler returned {out.shape}; expected (N, 3) or (N, 4).")
        lin[s:s + chunk] = srgb_to_linear(np.clip(out[:, :3], 0.0, 1.0))
        if out.shape[1] == 4 and base is not None:
            w = np.clip(out[:, 3:4], 0.0, 1.0)
            lin[s:s + chunk] = w * lin[s:s + chunk] + (1.0 - w) * base[s:s + chunk]
        elif out.shape[1] == 4:
            if alpha is None:
                alpha = np.ones(n)
            alpha[s:s + chunk] = out[:, 3]
        _report(progress, 0.5 + 0.35 * min(s + chunk, n) / max(n, 1), "Sampling colours")
    return _finish(texels, lin, alpha=alpha, progress=progress)


def sample_pixels(image, xy):
    """Bilinear lookup of an (H, W, C) image (row 0 = top) at continuous pixel coordinates ``xy`` (N, 2; pixel
    centres at +0.5), clamped to the image. Keeps the image's float precision (float32 stays float32)."""
    img = np.asarray(image)
    h, w = img.shape[:2]
    x = np.clip(np.asarray(xy[:, 0], dtype=np.float64) - 0.5, 0, w - 1)
    y = np.clip(np.asarray(xy[:, 1], dtype=np.float64) - 0.5, 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def sample_image(image, uv):
    """Bilinear lookup of an (H, W, C) image (row 0 = top) at UVs (N, 2); returns float (N, C) in image units."""
    h, w = np.shape(image)[:2]
    uv = np.asarray(uv, dtype=np.float64)
    return sample_pixels(np.asarray(image, dtype=np.float64), np.stack([uv[:, 0] * w, (1.0 - uv[:, 1]) * h], 1))


def resample_texture(loop_uvs, image, size, progress=None):
    """Re-bake ``image`` (H, W, 4 uint8, row 0 = top) at ``size`` through the same UVs ``loop_uvs``.

    Every texel of the new image inside a UV triangle takes the old image's bilinear value at its own UV
    (barycentric on the triangle's corner UVs); the gutter is then refilled from the nearest chart, so a
    texture taken to another size is as seam-safe as a fresh bake. Returns a ``BakeResult``.
    """
    uv = np.asarray(loop_uvs, dtype=np.float64)
    texels = rasterize(uv, size, progress=progress)
    texel_uv = _interpolate(texels, uv.astype(np.float32))
    src = np.asarray(image)
    if src.ndim != 3 or src.shape[2] != 4 or src.dtype != np.uint8:
        raise InputError(f"The texture to re-bake must be (H, W, 4) uint8, got {src.shape} {src.dtype}.")
    values = sample_image(src, texel_uv)
    h, w = _size_hw(size)
    out = np.zeros((h, w, 4), np.uint8)
    out[texels.rows, texels.cols] = np.clip(np.rint(values), 0, 255).astype(np.uint8)
    coverage = np.zeros((h, w), bool)
    coverage[texels.rows, texels.cols] = True
    face_map = np.full((h, w), -1, np.int32)
    face_map[texels.rows, texels.cols] = texels.face
    fill_gutter(out, coverage)
    _report(progress, 1.0, "Re-baking the texture")
    return BakeResult(out, coverage, face_map, texels)

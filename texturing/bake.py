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

The UV triangles are rasterised by the shared scanline rasteriser (``geometry.raster.face_map``): no Python
loop runs over texels, rows or triangles.

Memory: the rasteriser writes only a face map (one int32 per texel); barycentrics, positions, normals and
colours are evaluated ``CHUNK_TEXELS`` texels at a time from each triangle's barycentric planes and written
straight into the image, and the gutter fill works a band of rows at a time. A 4096² bake (about 8 M covered
texels) peaks at about 350 MB above its inputs, the result included (it held ~0.8-1.6 GB of per-texel
float64 arrays at once before). ``tools/bench_bake.py --memory`` measures it.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..errors import InputError
from ..geometry.mesh import vertex_normals
from ..geometry.colour import linear_to_srgb8, srgb_to_linear
from ..geometry.raster import barycentric_planes, face_map

from .tuning import (BATCH_TEXELS as _BATCH_TEXELS, CHUNK_TEXELS, GUTTER_BLOCK, GUTTER_MARGIN, GUTTER_ROWS as _GUTTER_ROWS,
                     GUTTER_TILE, SAMPLER_CHUNK_TEXELS, SCAN_ROW_COST)

VALID_SIZES = (256, 512, 1024, 2048, 4096)
_EDGE_EPS = 1e-6


@dataclass
class Texels:
    """The covered texels of a UV layout: row/column, the triangle each lies in and its barycentrics."""
    rows: np.ndarray   # (N,) int32
    cols: np.ndarray   # (N,) int32
    face: np.ndarray   # (N,) int32
    bary: np.ndarray   # (N, 3) float32, weights of the triangle's corners 0, 1, 2
    size: tuple        # (H, W)


class BakeResult:
    """A baked texture: ``image`` (H, W, 4) uint8 sRGB, row 0 = top; ``coverage`` (H, W) bool, texel centre
    inside some UV triangle; ``face_map`` (H, W) int32, the triangle covering the texel, -1 for gutter texels.
    ``texels`` (the covered texels as one ``Texels`` record) is built on first use only: at 4096² it is as
    large as the image and the face map together."""

    def __init__(self, image, coverage, face_map, texels=None, layout=None):
        self.image, self.coverage, self.face_map = image, coverage, face_map
        self._texels, self._layout = texels, layout

    @property
    def texels(self):
        if self._texels is None:
            self._texels = self._layout.texels()
        return self._texels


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


class _Layout:
    """The UV triangles rasterised into a face map: which triangle covers each texel (-1: none), plus each
    triangle's barycentric planes, from which a texel's barycentrics are evaluated when they are needed,
    a chunk at a time, instead of being stored for every texel."""

    def __init__(self, loop_uvs, size, progress=None):
        uv = np.asarray(loop_uvs, dtype=np.float64)
        if uv.ndim != 3 or uv.shape[1:] != (3, 2):
            raise InputError(f"UVs must be given per face corner as (F, 3, 2), got {uv.shape}.")
        self.size = h, w = _size_hw(size)
        # pixel space: x to the right, y down; texel centres at integer + 0.5
        px = uv[:, :, 0] * w
        py = (1.0 - uv[:, :, 1]) * h
        self.A, self.B, self.C, _ = planes = barycentric_planes(px, py)
        self.face_map = face_map(px, py, h, w, _EDGE_EPS, max(_BATCH_TEXELS // SCAN_ROW_COST, 1), planes=planes,
                                 progress=lambda f: _report(progress, 0.5 * f, "Rasterising UVs"))
        self._covered = None

    @property
    def covered(self):
        """Flat indices (int32 below 2³¹ texels) of the covered texels, in row-major order."""
        if self._covered is None:
            idx = np.flatnonzero(self.face_map.reshape(-1) >= 0)
            self._covered = idx.astype(np.int32) if self.face_map.size < 2 ** 31 else idx
        return self._covered

    def barycentrics(self, flat_idx, face):
        """(N, 3) float32 barycentrics of texels (flat indices) inside their triangles ``face``."""
        w = self.size[1]
        x = (flat_idx % w).astype(np.float64) + 0.5
        y = (flat_idx // w).astype(np.float64) + 0.5
        b = self.A[face] * x[:, None] + self.B[face] * y[:, None] + self.C[face]
        b = np.clip(b, 0.0, 1.0).astype(np.float32)
        b /= np.maximum(b.sum(axis=1, keepdims=True), np.float32(1e-12))
        return b

    def chunks(self, chunk=CHUNK_TEXELS):
        """(flat indices, faces, barycentrics) of the covered texels, ``chunk`` at a time."""
        covered = self.covered
        flat_faces = self.face_map.reshape(-1)
        for s in range(0, len(covered), chunk):
            idx = covered[s:s + chunk]
            face = flat_faces[idx]
            yield idx, face, self.barycentrics(idx, face)

    def release(self):
        self._covered = None

    def texels(self):
        idx = self.covered
        w = self.size[1]
        face = self.face_map.reshape(-1)[idx]
        return Texels(rows=(idx // w).astype(np.int32), cols=(idx % w).astype(np.int32), face=face.astype(np.int32),
                      bary=self.barycentrics(idx, face), size=self.size)


class _GivenTexels:
    """A layout from a ``Texels`` record the caller already has (the ``texels=`` argument)."""

    def __init__(self, texels):
        self._t = texels
        self.size = h, w = texels.size
        self.face_map = np.full((h, w), -1, dtype=np.int32)
        self.face_map[texels.rows, texels.cols] = texels.face

    def chunks(self, chunk=CHUNK_TEXELS):
        t, w = self._t, self.size[1]
        for s in range(0, len(t.rows), chunk):
            idx = t.rows[s:s + chunk].astype(np.int64) * w + t.cols[s:s + chunk]
            yield idx, t.face[s:s + chunk], t.bary[s:s + chunk]

    def release(self):
        pass

    def texels(self):
        return self._t


def rasterize(loop_uvs, size, progress=None):
    """Texels whose centres lie in the UV triangles ``loop_uvs`` (F, 3, 2). Returns ``Texels``.

    A texel on an edge shared by two triangles is listed once, for one of them. (The bakes themselves keep
    only the face map and evaluate barycentrics per chunk; this record holds every covered texel at once.)
    """
    return _Layout(loop_uvs, size, progress).texels()


def nearest_covered(coverage):
    """(rows, cols), int32 (H, W): a nearest covered texel of every texel, worked out in tiles.

    One distance transform of a whole 2048² texture is a single native call of 0.5-1.4 s (5 s at 4096²) that
    a job's cancel check waits for; a tile's, with ``GUTTER_MARGIN`` texels of its neighbours around it, is a
    small fraction of that. Within the margin of a chart the tile's answer is the nearest texel of the whole
    texture (anything outside the window is farther). Texels farther from every chart, which only mipmaps
    read, get a covered texel of the nearest covered ``GUTTER_BLOCK``² block."""
    h, w = coverage.shape
    ir, ic = np.empty((h, w), np.int32), np.empty((h, w), np.int32)
    far = np.ones((h, w), bool)
    t, m = GUTTER_TILE, GUTTER_MARGIN
    for r0 in range(0, h, t):
        for c0 in range(0, w, t):
            r1, c1 = min(h, r0 + t), min(w, c0 + t)
            wr, wc = max(0, r0 - m), max(0, c0 - m)
            window = coverage[wr:min(h, r1 + m), wc:min(w, c1 + m)]
            if not window.any():
                continue
            d, (sr, sc) = ndimage.distance_transform_edt(~window, return_indices=True)
            core = (slice(r0 - wr, r1 - wr), slice(c0 - wc, c1 - wc))
            ir[r0:r1, c0:c1], ic[r0:r1, c0:c1] = sr[core] + wr, sc[core] + wc
            far[r0:r1, c0:c1] = d[core] > m
    if far.any():
        k = GUTTER_BLOCK
        hb, wb = -(-h // k), -(-w // k)
        padded = np.zeros((hb * k, wb * k), bool)
        padded[:h, :w] = coverage
        blocks = padded.reshape(hb, k, wb, k).transpose(0, 2, 1, 3).reshape(hb, wb, k * k)
        first, empty = blocks.argmax(axis=2), ~blocks.any(axis=2)  # a covered texel of each block that has one
        del padded, blocks
        _, (br, bc) = ndimage.distance_transform_edt(empty, return_indices=True)
        for r0 in range(0, h, k * 8):  # a band of rows at a time keeps the index arrays small
            fr, fc = np.nonzero(far[r0:r0 + k * 8])
            fr += r0
            b_r, b_c = br[fr // k, fc // k], bc[fr // k, fc // k]
            f = first[b_r, b_c]
            ir[fr, fc], ic[fr, fc] = b_r * k + f // k, b_c * k + f % k
    return ir, ic


def fill_gutter(rgba, coverage):
    """Give every uncovered texel the value of the nearest covered texel (in place). Returns ``rgba``."""
    if coverage.all() or not coverage.any():
        return rgba
    h, w = coverage.shape
    ir, ic = nearest_covered(coverage)
    flat = rgba.reshape(h * w, -1)
    # a band of rows at a time (covered texels are their own nearest, so reads never see a written texel)
    for r0 in range(0, h, _GUTTER_ROWS):
        r1 = min(h, r0 + _GUTTER_ROWS)
        src = ir[r0:r1].reshape(-1).astype(np.int64) * w + ic[r0:r1].reshape(-1)
        flat[r0 * w:r1 * w] = flat[src]
    return rgba


def _bake(layout, corner_colours, progress, stage, sample=None):
    """Write each chunk's colours into a new image, fill the gutter; ``corner_colours`` (F, 3, 3) linear, or
    ``sample(flat_idx, face, bary) -> (linear rgb (N, 3), alpha (N,) or None)``."""
    h, w = layout.size
    img = np.zeros((h, w, 4), dtype=np.uint8)
    flat = img.reshape(h * w, 4)
    total = max(int((layout.face_map >= 0).sum()), 1)
    done = 0
    for idx, face, bary in layout.chunks():
        if sample is None:
            lin, alpha = _interpolate_faces(corner_colours, face, bary), None
        else:
            lin, alpha = sample(idx, face, bary)
        flat[idx, :3] = linear_to_srgb8(lin)
        flat[idx, 3] = 255 if alpha is None else np.round(np.clip(alpha, 0, 1) * 255.0)
        done += len(idx)
        _report(progress, 0.5 + 0.35 * done / total, stage)
    layout.release()
    coverage = layout.face_map >= 0
    _report(progress, 0.85, "Filling texture gutter")
    fill_gutter(img, coverage)
    _report(progress, 1.0, "Baked texture")
    return BakeResult(image=img, coverage=coverage, face_map=layout.face_map, layout=layout)


def _layout(loop_uvs, size, progress, texels):
    return _GivenTexels(texels) if texels is not None else _Layout(loop_uvs, size, progress)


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
    layout = _layout(loop_uvs, size, progress, texels)
    _report(progress, 0.5, "Interpolating colours")
    return _bake(layout, corner.astype(np.float32), progress, "Interpolating colours")


def _interpolate_faces(corner_values, face, bary):
    """Barycentric interpolation of per-corner values (F, 3, C) for texels in ``face`` with ``bary``: (N, C)."""
    c = corner_values[face]                       # (N, 3, C)
    out = c[:, 0] * bary[:, 0:1]
    out += c[:, 1] * bary[:, 1:2]
    out += c[:, 2] * bary[:, 2:3]
    return out


def _interpolate(texels, corner_values):
    """Barycentric interpolation of per-corner values (F, 3, C) at the texels: (N, C) float32."""
    return _interpolate_faces(corner_values, texels.face, texels.bary)


def _surface(verts, faces, normals, face, bary):
    corner = faces[face]
    b = bary.astype(np.float64)
    # corner by corner (an einsum over (N, 3, 3) gathers is several times slower at millions of texels)
    pos = b[:, 0:1] * verts[corner[:, 0]]
    nrm = b[:, 0:1] * normals[corner[:, 0]]
    for k in (1, 2):
        pos += b[:, k:k + 1] * verts[corner[:, k]]
        nrm += b[:, k:k + 1] * normals[corner[:, k]]
    nrm /= np.maximum(np.sqrt(np.einsum("nc,nc->n", nrm, nrm))[:, None], 1e-30)
    return pos, nrm


def texel_surface(texels, verts, faces, normals=None):
    """3D position and unit normal of every covered texel (barycentric on the mesh), both (N, 3)."""
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    normals = vertex_normals(verts, faces) if normals is None else np.asarray(normals, dtype=np.float64)
    return _surface(verts, faces, normals, texels.face, texels.bary)


def bake_sampler(loop_uvs, faces, verts, sampler, size=2048, normals=None, progress=None, chunk=SAMPLER_CHUNK_TEXELS,
                 texels=None, under=None):
    """Bake colours given by ``sampler(positions (N, 3), normals (N, 3), face_index (N,))`` per texel.

    The sampler returns sRGB colours in [0, 1], (N, 3), or (N, 4) with a fourth channel: the image's alpha, or, when
    ``under`` (per-vertex (V, 3) sRGB colours of the mesh) is given, the weight of the sampled colour over those
    vertex colours interpolated at the texel (in linear light; the image is then opaque) — or over the colours
    ``under(face_index, bary) -> (N, 3)`` sRGB gives per texel, when ``under`` is a function. It is called in chunks of
    at most ``chunk`` texels; positions and normals are barycentric on the mesh (normals from the vertex
    normals, renormalised). ``verts`` may be any placement of the same topology — e.g. the mesh posed as
    in the photo, so the sampler can project positions straight into the photo — the UVs only depend on
    the faces. Returns a ``BakeResult``.
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    normals = vertex_normals(verts, faces) if normals is None else np.asarray(normals, dtype=np.float64)
    layout = _layout(loop_uvs, size, progress, texels)
    chunk = max(int(chunk), 1)
    under_lin = None
    if callable(under):
        under_at = under
    elif under is not None:
        col = np.asarray(under, dtype=np.float64)
        if col.ndim != 2 or col.shape[1] < 3 or len(col) != len(verts):
            raise InputError(f"Vertex colours under the sampler must be (V, 3) for the mesh, got {col.shape}.")
        under_lin = srgb_to_linear(np.clip(col[:, :3], 0.0, 1.0))

        def under_at(face, bary):
            corner = faces[face]
            return sum(bary[:, k:k + 1] * under_lin[corner[:, k]] for k in range(3))

    def sample(idx, face, bary):
        lin, alpha = np.empty((len(idx), 3), np.float32), None
        for s in range(0, len(idx), chunk):  # the sampler's own chunk size, inside the bake's chunk
            pos, nrm = _surface(verts, faces, normals, face[s:s + chunk], bary[s:s + chunk])
            out = np.asarray(sampler(pos, nrm, face[s:s + chunk]), dtype=np.float64)
            if out.ndim != 2 or out.shape[0] != len(pos) or out.shape[1] not in (3, 4):
                raise InputError(f"The colour sampler returned {out.shape}; expected (N, 3) or (N, 4).")
            lin[s:s + chunk] = srgb_to_linear(np.clip(out[:, :3], 0.0, 1.0))
            if out.shape[1] == 4 and under is not None:   # the sampled colour's weight over the colours under it
                b = bary[s:s + chunk].astype(np.float64)
                base = under_at(face[s:s + chunk], b)
                if under_lin is None:
                    base = srgb_to_linear(np.clip(np.asarray(base, dtype=np.float64), 0.0, 1.0))
                w = np.clip(out[:, 3:4], 0.0, 1.0)
                lin[s:s + chunk] = w * lin[s:s + chunk] + (1.0 - w) * base
            elif out.shape[1] == 4:
                if alpha is None:
                    alpha = np.ones(len(idx))
                alpha[s:s + chunk] = out[:, 3]
        return lin, alpha

    return _bake(layout, None, progress, "Sampling colours", sample=sample)




def _resize_channel(values, size):
    """One (H, W) float32 channel at ``size`` (h, w): the area average of each new texel's footprint when it
    shrinks (Pillow's box filter: a texel of a 4096² texture taken to 1024² is the mean of its 4×4 source
    texels, so fine detail cannot alias), bilinear between texel centres when it grows."""
    from PIL import Image

    h, w = size
    src = Image.fromarray(np.ascontiguousarray(values, dtype=np.float32))  # mode F
    shrink = h < values.shape[0] or w < values.shape[1]
    out = src.resize((w, h), resample=Image.Resampling.BOX if shrink else Image.Resampling.BILINEAR)
    return np.asarray(out, dtype=np.float32)


def resample_texture(loop_uvs, image, size, progress=None):
    """Re-bake ``image`` (H, W, 4 uint8, row 0 = top) at ``size`` through the same UVs ``loop_uvs``.

    Both images share the UV layout, so a new texel's UV is its own centre: the texture is resized (colour
    averaged in linear light, alpha as it is), prefiltered when it shrinks, bilinear when it grows. Texels
    inside a UV triangle at the new size keep that value; the gutter is then refilled from the nearest chart,
    so a texture taken to another size is as seam-safe as a fresh bake. Returns a ``BakeResult``.
    """
    src = np.asarray(image)
    if src.ndim != 3 or src.shape[2] != 4 or src.dtype != np.uint8:
        raise InputError(f"The texture to re-bake must be (H, W, 4) uint8, got {src.shape} {src.dtype}.")
    layout = _Layout(loop_uvs, size, progress=progress)
    h, w = layout.size
    idx = layout.covered
    out = np.zeros((h, w, 4), np.uint8)
    flat = out.reshape(h * w, 4)
    to_linear = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
    for c in range(4):  # one channel at a time: the float copy of a 4096² channel is 64 MB
        chan = to_linear[src[:, :, c]] if c < 3 else src[:, :, c].astype(np.float32) / np.float32(255.0)
        res = _resize_channel(chan, (h, w)).reshape(-1)[idx]
        del chan
        flat[idx, c] = linear_to_srgb8(res) if c < 3 else np.clip(np.rint(res * 255.0), 0, 255).astype(np.uint8)
        _report(progress, 0.5 + 0.1 * (c + 1), "Re-baking the texture")
    layout.release()
    coverage = layout.face_map >= 0
    fill_gutter(out, coverage)
    _report(progress, 1.0, "Re-baking the texture")
    return BakeResult(out, coverage, layout.face_map, layout=layout)

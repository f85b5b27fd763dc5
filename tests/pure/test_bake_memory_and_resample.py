"""Two properties of texturing.bake a user sees at 4096²: the bake's extra memory, and re-baking to a smaller
size without aliasing.

Memory: tracemalloc traces numpy's buffers; the peak above what existed before the call (the result
included) must stay under 400 MiB for a 4096² bake with a realistic half-covered layout (the layout, not
the mesh size, decides the texel arrays). Resampling: the oracle for a texture taken from 4096² to 1024² is
the mean of each new texel's 4×4 source texels in linear light (its footprint); taken up, bilinear between
texel centres. A fine grating aliases into a coarse false pattern under point sampling, not under the mean.
"""

import tracemalloc

import numpy as np
import pytest

from character_from_photo.geometry import image as image_ops
from character_from_photo.texturing import bake
from character_from_photo.geometry.colour import linear_to_srgb, linear_to_srgb8, srgb_to_linear

MIB = 1 << 20


def _grid(n, scale=0.72, offset=0.14):
    """An n×n grid of quads (2 triangles each) on the plane z = sin, UVs = its (x, y) squeezed into the square."""
    g = np.linspace(0, 1, n + 1)
    x, y = np.meshgrid(g, g, indexing="xy")
    verts = np.stack([x.ravel(), y.ravel(), 0.05 * np.sin(6 * x.ravel()) * np.cos(5 * y.ravel())], 1)
    i = np.arange(n)[None, :] + (n + 1) * np.arange(n)[:, None]
    quads = np.stack([i, i + 1, i + n + 2, i + n + 1], -1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    uv = offset + scale * verts[:, :2]
    return verts, faces, uv[faces].astype(np.float32)


def _peak_extra(fn):
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        res = fn()
        return res, (tracemalloc.get_traced_memory()[1] - base) / MIB
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_4096_bake_stays_under_400_mib_extra():
    verts, faces, loop_uvs = _grid(120)   # 28 800 triangles covering ~52 % of the texture
    colours = (0.5 + 0.4 * np.sin(5 * verts)).astype(np.float32)

    def sampler(p, n, f):
        return 0.5 + 0.4 * np.sin(5 * p)

    res, peak = _peak_extra(lambda: bake.bake_sampler(loop_uvs, faces, verts, sampler, size=4096))
    assert 0.45 < res.coverage.mean() < 0.6
    assert peak < 400, f"4096² sampler bake: {peak:.0f} MiB extra at its peak"
    res2, peak2 = _peak_extra(lambda: bake.bake_vertex_colors(loop_uvs, faces, colours, size=4096))
    assert peak2 < 400, f"4096² vertex-colour bake: {peak2:.0f} MiB extra at its peak"
    # the two bakes of the same smooth field agree (and so the chunked paths hold the right texels)
    diff = np.abs(res.image[res.coverage].astype(int) - res2.image[res2.coverage].astype(int))[:, :3]
    assert np.percentile(diff, 99) <= 2


def _square_uvs():
    """Two triangles covering the whole UV square: every texel is inside, the mapping is the identity."""
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    return np.stack([uv[[0, 1, 2]], uv[[0, 2, 3]]])


def _grating(size, period_px):
    """(size, size, 4) uint8 and its linear RGB (float32): a fine diagonal sinusoidal grating, alpha 255."""
    t = (np.arange(size, dtype=np.float32) + 0.5) * np.float32(2 * np.pi / period_px)
    v = 0.5 + 0.5 * np.sin(np.add.outer(0.6 * t, t))                         # rows, columns
    w = np.broadcast_to((0.5 + 0.4 * np.cos(t / 1.3))[:, None], v.shape)
    img = np.full((size, size, 4), 255, np.uint8)
    for k, chan in enumerate((v, 1 - v, w)):
        img[..., k] = linear_to_srgb8(chan)
    lut = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
    return img, lut[img[..., :3]]


def test_shrinking_4096_to_1024_is_prefiltered():
    src, lin = _grating(4096, period_px=2.7)  # ~0.37 cycles per source texel: far above 1024²'s Nyquist limit
    res = bake.resample_texture(_square_uvs(), src, 1024)
    assert res.coverage.all()
    oracle = lin.reshape(1024, 4, 1024, 4, 3).mean(axis=(1, 3), dtype=np.float64)  # each new texel's footprint
    want = np.round(linear_to_srgb(oracle) * 255)
    err = np.abs(res.image[..., :3].astype(float) - want)
    assert err.max() <= 1.0, err.max()
    # the mean is nearly flat; point sampling of the same grating would swing across most of the range
    assert np.ptp(res.image[..., 0].astype(int)) < 60
    assert np.all(res.image[..., 3] == 255)


def test_growing_is_bilinear_between_texel_centres():
    src, lin = _grating(256, period_px=9.0)
    res = bake.resample_texture(_square_uvs(), src, 512)
    r, c = np.mgrid[0:512, 0:512] + 0.5
    xy = np.stack([c.ravel() / 2.0, r.ravel() / 2.0], 1)                 # new texel centres in source pixels
    want = np.round(linear_to_srgb(image_ops.sample_pixels(lin, xy)) * 255).reshape(512, 512, 3)
    assert np.abs(res.image[..., :3].astype(float) - want).max() <= 1.0

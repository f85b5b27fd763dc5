"""The gutter fill's nearest covered texel, found tile by tile (so no single native call runs for seconds at
2048² and up), against scipy's distance transform of the whole texture (the oracle): within GUTTER_MARGIN of a
chart the same distance, everywhere a covered texel."""

import numpy as np
from scipy import ndimage

from character_from_photo.texturing import bake
from character_from_photo.texturing.tuning import GUTTER_MARGIN, GUTTER_TILE


def _charts(size=1024, n=60, seed=26):
    """Blobs of covered texels of many sizes, some across tile borders, with wide empty space between."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:size, :size]
    cov = np.zeros((size, size), bool)
    for _ in range(n):
        cy, cx = rng.uniform(0, size, 2)
        ry, rx = rng.uniform(3, 60, 2)
        cov |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1
    cov[GUTTER_TILE - 2:GUTTER_TILE + 2, 10:200] = True  # a thin chart on a tile border
    return cov


def test_nearest_covered_matches_the_whole_texture_transform():
    cov = _charts()
    d, _ = ndimage.distance_transform_edt(~cov, return_indices=True)
    ir, ic = bake.nearest_covered(cov)
    h, w = cov.shape
    got = np.hypot(ir - np.arange(h)[:, None], ic - np.arange(w)[None, :])
    assert cov[ir, ic].all(), "a texel took its colour from an uncovered texel"
    near = d <= GUTTER_MARGIN
    assert near.mean() < 0.9 and (~near).any()  # the case has far texels as well
    assert np.allclose(got[near], d[near]), np.abs(got[near] - d[near]).max()
    assert np.all(got[~near] >= d[~near] - 1e-9)


def test_fill_gutter_gives_every_texel_a_covered_colour():
    cov = _charts(512, 20)
    rgba = np.zeros((512, 512, 4), np.uint8)
    rgba[cov] = np.random.default_rng(1).integers(1, 255, (int(cov.sum()), 4), dtype=np.uint8)
    d, (gr, gc) = ndimage.distance_transform_edt(~cov, return_indices=True)
    out = bake.fill_gutter(rgba.copy(), cov)
    near = d <= GUTTER_MARGIN
    assert (out[~cov] > 0).all(axis=-1).all()
    # within the margin the colour is the nearest covered texel's (ties: either of them is right)
    tie_free = near & (d > 0)
    same = (out[tie_free] == rgba[gr, gc][tie_free]).all(axis=-1)
    assert same.mean() > 0.97

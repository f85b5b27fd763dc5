"""The photo's light as the fill measures it (``Matcap``: the seen garments' brightness against their front colour by
surface direction), and the per-group weighted median both it and the fill's band statistics take
(``texturing/photo/fill.py``)."""

import numpy as np

from .tuning import MATCAP_BINS, MATCAP_SMOOTH, MIN_SHADE_SAMPLES, SHADE_DEADBAND, SHADE_MAX, SHADE_MIN, SHADE_PRIOR


def weighted_median(groups, values, weights, n_groups):
    """Per-group weighted median of each column of ``values`` (N, C): (n_groups, C), and each group's total weight
    (groups without samples get 0 and NaN)."""
    C = values.shape[1]
    out = np.full((n_groups, C), np.nan)
    total = np.bincount(groups, weights=weights, minlength=n_groups)
    if not len(groups):
        return out, total
    for c in range(C):
        order = np.lexsort((values[:, c], groups))
        g, v, w = groups[order], values[order, c], weights[order]
        cum = np.cumsum(w)
        start = np.searchsorted(g, np.arange(n_groups))          # first sample of each group
        before = np.where(start > 0, cum[np.maximum(start - 1, 0)], 0.0)
        pos = np.searchsorted(cum, before + 0.5 * total)          # first sample whose cumulative weight passes half
        has = total > 0
        out[has, c] = v[np.minimum(pos[has], len(v) - 1)]
    return out, total


class Matcap:
    """The photo's light as a function of the surface's direction in the camera frame: the median brightness of
    the seen garments against their front colour, in ``MATCAP_BINS``² bins of the normal's (x, y) (pulled towards 1
    where few samples speak, ``SHADE_PRIOR``), holes filled from the nearest bins, smoothed, then moved
    ``SHADE_DEADBAND`` towards 1 (within it: 1). A point facing away is shaded as the same direction turned to face the camera
    (x mirrored): the back lit as a photo taken from behind under the same light would show it, so the rims meet
    it without a step and the middle of the back is as bright as the middle of the front."""

    def __init__(self, normals, ratio):
        from scipy.ndimage import distance_transform_edt, uniform_filter

        n = MATCAP_BINS
        ij = self._bins(normals)
        med, cnt = weighted_median(ij, np.asarray(ratio)[:, None], np.ones(len(ij)), n * n)
        has = (cnt >= MIN_SHADE_SAMPLES).reshape(n, n)
        grid = np.ones((n, n))
        if has.any():
            # towards 1 where few samples say otherwise
            shrunk = 1.0 + (med[:, 0] - 1.0) * cnt / (cnt + SHADE_PRIOR)
            grid = np.where(has, shrunk.reshape(n, n), np.nan)
            _, (ri, ci) = distance_transform_edt(~has, return_indices=True)
            grid = uniform_filter(grid[ri, ci], size=MATCAP_SMOOTH, mode="nearest") - 1.0
            # and no correction for a few per cent, after the smoothing (which would spread one bin's few per cent
            # over its neighbours): a flat light stays flat, a real one loses the deadband without a step
            grid = 1.0 + np.sign(grid) * np.maximum(np.abs(grid) - SHADE_DEADBAND, 0.0)
        self.grid = np.clip(grid, SHADE_MIN, SHADE_MAX)

    @staticmethod
    def _bins(normals):
        n = MATCAP_BINS
        q = np.clip(((np.asarray(normals)[:, :2] + 1.0) * 0.5 * n).astype(np.int64), 0, n - 1)
        return q[:, 1] * n + q[:, 0]

    def __call__(self, normals):
        """(N,) brightness factor for camera-frame unit normals (facing away: seen from behind), bilinear between
        the bins' centres."""
        from scipy.ndimage import map_coordinates

        m = np.array(normals, dtype=np.float64)
        away = m[:, 2] < 0
        m[away, 0] *= -1.0
        q = (m[:, :2] + 1.0) * 0.5 * MATCAP_BINS - 0.5          # bin coordinates, centres at integers
        return map_coordinates(self.grid, [q[:, 1], q[:, 0]], order=1, mode="nearest")

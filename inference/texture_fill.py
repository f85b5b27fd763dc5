"""The colours the photo does not show (the back, and whatever a limb hides), built per part from the part's own
seen colours — never mirrored from the front, never taken from another part.

Per part (``texture_parts``: head, torso, sleeves, legs, …) and per band of its axis (``BIN_M`` wide, so the
waistband, a sleeve's hem and the hairline stay at their heights), the *dominant* colour is found in two steps:
1. the weighted median of the part's seen colours at its sides, i.e. the outermost ring the photo shows: weights
   rise from 0 at ``RIM_FROM`` × to 1 at the ``RIM_PERCENTILE``-th percentile of the part's seen azimuths about its
   axis away from the camera (``texture_parts.part_coordinates``; a torso is seen further round than a thin leg).
   What the photo shows at a garment's sides continues round its back, while openings, prints, buttons, straps and
   faces sit on the front;
2. consecutive bands whose side colours are one garment under other light (``same_garment``: brighter or darker,
   same hue) form a run (a shirt, then the trousers from the waistband down); each run takes the median of its seen
   colours of any azimuth that match their band's side colour, weighted towards the middle of the front
   (``FRONT_FLOOR`` + cos azimuth): the garment as the front shows it, lit from the camera's side rather than at a
   grazing angle — as the back would be in a photo taken from behind — without the features that differ from it.
A band without side colours of its own takes the nearest bands' values along the axis.
The bands are then smoothed along the axis (a running median over ``SMOOTH_BANDS``, which keeps steps such as a
hem). A part the photo does not show at all takes its left/right counterpart's profile, else the median of
everything seen.

The head (with the neck) has one more rule: the back of the head is hair down to the mouth's level for anyone whose
top of the head shows hair (short hair covers the back of the skull to the nape even where the sides show ears),
so those bands take the colour of the top of the head (``HAIR_TOP_M``; a bald head gives skin); below, the side rule
applies (long hair seen at the sides of the neck carries over the back of the neck, a bare neck stays skin).

The fill of an unseen vertex is its dominant colour plus the residual of the seen colours around it (photo minus
dominant) carried into the unseen area and fading over ``DECAY_M`` (a screened Laplace solve on the part's own edges,
edge weights 1/length²): the seam at the silhouette is continuous, and a front feature at the rim fades within a few
centimetres instead of being copied onto the back.
"""

import numpy as np

from .texture_parts import HEAD, PARTS, mirror_part, part_coordinates

BIN_M = 0.02        # metres along a part's axis per band of statistics
RIM_PERCENTILE = 90.0  # a part's seen azimuths: this percentile is its rim…
RIM_FROM = 0.5      # …and a seen sample's weight in the side statistics rises from this fraction of it to 1 at it
MIN_RIM_WEIGHT = 0.5  # a band with less side weight takes its neighbours' statistics
LIGHT_RATIO = 1.8   # a seen colour is the side's garment if brighter or darker by less than this factor…
HUE_TOL = 0.2      # …and its channels' log ratios differ from the side colour's by less than this
FRONT_FLOOR = 0.1   # a garment's front colour: its seen colours weighted by cos azimuth plus this
SMOOTH_BANDS = 5
HAIR_TOP_M = 0.04   # the top of the head: this far below its highest point
DECAY_M = 0.04      # metres over which the seen residual fades into the unseen area
SEEN_CONF = 0.5     # vertices at least this confident count as seen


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


def _spread(centres, med, valid):
    """Band values where valid, linearly interpolated (constant beyond the ends) elsewhere."""
    return np.stack([np.interp(centres, centres[valid], med[valid, c]) for c in range(med.shape[1])], 1)


def same_garment(colours, ref):
    """(N,) bool: ``colours`` could be ``ref`` (both (N, 3) sRGB) under other light: in log space, the shift shared by
    the three channels (shading) is under ``LIGHT_RATIO`` and what differs between the channels under ``HUE_TOL``."""
    d = np.log(colours + 0.02) - np.log(ref + 0.02)
    shade = d.mean(axis=1)
    return (np.abs(shade) < np.log(LIGHT_RATIO)) & (np.abs(d - shade[:, None]).max(axis=1) < HUE_TOL)


def _profile(s, az, seen, colours, lo, nb):
    """(B, 3) dominant colours of one part's bands (module docstring, steps 1–2), or None without seen colours."""
    if not seen.any():
        return None
    b = np.clip(((s - lo) / BIN_M).astype(np.int64), 0, nb - 1)
    ref = max(np.percentile(az[seen], RIM_PERCENTILE), 1.0)
    rim = np.clip((az - RIM_FROM * ref) / ((1.0 - RIM_FROM) * ref), 0.0, 1.0)
    sel = seen & (rim > 0)
    side, tot = weighted_median(b[sel], colours[sel], rim[sel], nb)
    valid = tot >= MIN_RIM_WEIGHT
    if not valid.any():
        valid = tot > 0
        if not valid.any():
            return None
    # runs of bands whose side colours are one garment (a shirt, then the trousers from the waistband down)
    run = np.full(nb, -1)
    first = None
    for k in np.nonzero(valid)[0]:          # a loop over a part's bands (tens), not over vertices
        if first is None or not same_garment(side[k][None], first[None])[0]:
            first = side[k]
            run[k] = run.max() + 1
        else:
            run[k] = run.max()
    # the garment as the front shows it: its seen colours of any azimuth over the whole run, towards the middle
    pick = seen & valid[b]
    pick[pick] = same_garment(colours[pick], side[b[pick]])
    front = FRONT_FLOOR + np.clip(np.cos(np.radians(az[pick])), 0.0, 1.0)
    med, tot = weighted_median(run[b[pick]], colours[pick], front, int(run.max()) + 1)
    out = side.copy()
    ok = valid & (tot[np.maximum(run, 0)] >= 1.0)
    out[ok] = med[run[ok]]
    out = _spread((np.arange(nb) + 0.5) * BIN_M, out, valid)
    if nb >= 3:
        from scipy.ndimage import median_filter
        out = median_filter(out, size=(min(SMOOTH_BANDS, nb | 1), 1), mode="nearest")
    return out


def dominant_colours(verts, parts, axes, colours, seen, head_levels=None):
    """(V, 3) dominant colour of each vertex's part at its height along the part's axis (see module docstring).
    ``head_levels``: the mouth's position along the head's axis (metres), for the hair rule (None: not applied)."""
    s, az = part_coordinates(verts, parts, axes)
    mirror = mirror_part()
    fallback = np.median(colours[seen], axis=0) if seen.any() else np.full(3, 0.5)
    prof = {}
    for p in range(len(PARTS)):
        idx = np.nonzero(parts == p)[0]
        if not len(idx):
            continue
        lo = s[idx].min()
        nb = max(1, int(np.ceil((s[idx].max() - lo) / BIN_M)) + 1)
        vals = _profile(s[idx], az[idx], seen[idx], colours[idx], lo, nb)
        if vals is None:
            continue
        if p == HEAD and head_levels is not None:
            top = idx[seen[idx] & (s[idx] > s[idx].max() - HAIR_TOP_M)]
            if len(top):
                centres = lo + (np.arange(nb) + 0.5) * BIN_M
                vals[centres >= head_levels] = np.median(colours[top], axis=0)
        prof[p] = (lo + (np.arange(nb) + 0.5) * BIN_M, vals)
    out = np.empty((len(verts), 3))
    for p in range(len(PARTS)):
        idx = np.nonzero(parts == p)[0]
        if not len(idx):
            continue
        src = prof.get(p) or prof.get(int(mirror[p]))
        if src is None:
            out[idx] = fallback
            continue
        centres, vals = src
        out[idx] = np.stack([np.interp(s[idx], centres, vals[:, c]) for c in range(3)], 1)
    return out


def part_laplacian(verts, faces, parts):
    """Sparse V×V Laplacian over the edges whose two ends are in the same part, edge weights 1/length²."""
    import scipy.sparse as sp

    f = np.asarray(faces, dtype=np.int64)
    n = len(verts)
    key = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    e = np.unique(key[:, 0] * n + key[:, 1])
    i, j = e // n, e % n
    keep = parts[i] == parts[j]
    i, j = i[keep], j[keep]
    w = 1.0 / np.maximum(np.sum((verts[i] - verts[j]) ** 2, axis=1), 1e-8)
    A = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)).tocsr()
    deg = np.asarray(A.sum(axis=1)).ravel()
    return sp.diags(deg) - A


def fade_residual(L, known, residual, decay=DECAY_M):
    """The residual (V, C) at ``known`` vertices carried into the others, fading over ``decay`` metres."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    n = L.shape[0]
    out = np.zeros((n, residual.shape[1]))
    out[known] = residual
    unknown = np.nonzero(~known)[0]
    if not len(unknown) or not known.any():
        return out
    L = L.tocsr()
    Luu = (L[unknown][:, unknown] + sp.identity(len(unknown)) / decay ** 2).tocsc()
    rhs = -(L[unknown][:, np.nonzero(known)[0]] @ residual)
    out[unknown] = splu(Luu).solve(rhs)
    return out


def fill_colours(verts, faces, parts, axes, colours, conf, head_levels=None):
    """(V, 3) fill colours and (V, 3) dominant colours: the fill is the seen colour where seen, elsewhere the part's
    dominant colour plus the faded residual of the seen colours around. ``colours`` are the photo's colours at the
    vertices (valid where ``conf`` > 0)."""
    verts = np.asarray(verts, dtype=np.float64)
    parts = np.asarray(parts, dtype=np.int64)
    seen = conf >= SEEN_CONF
    dom = dominant_colours(verts, parts, axes, colours, seen, head_levels)
    L = part_laplacian(verts, faces, parts)
    res = fade_residual(L, seen, colours[seen] - dom[seen])
    fill = np.clip(dom + res, 0.0, 1.0)
    fill[seen] = colours[seen]
    return fill, dom

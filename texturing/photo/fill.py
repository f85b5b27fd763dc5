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
   same hue) form a run (a shirt, then the trousers from the waistband down); each run takes the median of the seen
   colours, of any azimuth, of this part and the parts it joins (the trousers on the hips and the thighs) that are
   that garment, weighted towards the middle of the front (``FRONT_FLOOR`` + cos azimuth): the garment as the front
   shows it, lit from the camera's side rather than at a grazing angle — as the back would be in a photo taken
   from behind — without the features that differ from it.
A short run between two runs of one garment (a print that fills the photo's view of a chest whose sides the arms
hide) is a front feature and takes the garment around it. A band without side colours of its own takes the nearest
valid band's value along the axis, or, when its own seen
colours are nearer to them, the valid band's on its other side or (the hips) the thighs' garment: the front's evidence
only chooses among garments the sides show, so a print is never copied. A hand whose colour came out as a garment's
of the body around it (the fitted hand lay on the sleeve or the trousers in the photo) takes the face's skin; the
torso's sides ignore colours of the hair (unless it is skin-coloured) above ``HAIR_FROM`` of the shoulders' height,
and ones of the face's very hue unless the chest's front is skin-coloured too: long hair over the shoulders and
bare arms hanging beside the body are not the shirt. The photo's light (the
garments' seen brightness against their front colour by surface direction, ``Matcap``) then shades the dominant
colour, facing-away points as if turned to the camera: a statistic of the front, not a copy of it.
The bands are then smoothed along the axis (a running median over ``SMOOTH_BANDS``, which keeps steps such as a
hem). A point's dominant colour runs linearly between the band centres of one garment and steps at the band edge
between two (``Bands``; looked up per texel too, ``texture_texels``, so the step stays sharp between vertices). A
part the photo does not show at all takes its left/right counterpart's profile, else the median of everything
seen.

The head's side colours come from the photo's outline of the head at each band's height (just inside the person
mask, beside the fitted head), not from its vertices: the photo shows a head's sides as its outline (hair framing a
face, ears, the sides of a neck), which a fitted head never matches closely enough for its rim vertices to land on.
The head (with the neck) has one more rule: the back of the head is hair down to the mouth's level for anyone whose
top of the head shows hair (short hair covers the back of the skull to the nape even where the sides show ears),
so those bands take the colour of the top of the head (``hair``: what the photo shows at the head's top outline; a
bald head gives skin), and so do the bands further down to the lowest whose sides show that hair (long hair hangs on
to where the photo last shows it, behind a jaw that hides it); below, the side rule
applies (long hair seen at the sides of the neck carries over the back of the neck, a bare neck stays skin).

The fill of an unseen vertex is its dominant colour plus the residual of the seen colours around it (photo minus
dominant, where the photo shows the garment itself: a feature of another colour carries none) carried into the unseen
area and fading over ``DECAY_M`` (a screened Laplace solve on the part's own edges,
edge weights 1/length²): the seam at the silhouette is continuous, and a front feature at the rim fades within a few
centimetres instead of being copied onto the back.
"""

import numpy as np

from ...geometry.mesh import laplacian, unique_edges
from .parts import HEAD, PART_INDEX, PARTS, TORSO, compatible, mirror_part, part_coordinates

from . import labels as texture_labels
from .matcap import Matcap, weighted_median
from .tuning import (BARE_HUE_TOL, BIN_M, DECAY_M, FACE_AZ, FALLBACK_GREY, FRONT_FLOOR, GARMENT_LOG_FLOOR, HAIR_FROM,
                     HIPS_BELOW, HUE_TOL, INSERT_MAX_M, LIGHT_RATIO, MIN_BAND_SAMPLES, MIN_CHEST_SAMPLES,
                     MIN_FACE_SAMPLES, MIN_FRONT_WEIGHT, MIN_RIM_WEIGHT, RIM_FROM, RIM_PERCENTILE, SEEN_CONF,
                     SMOOTH_BANDS)

HANDS = (PART_INDEX["hand.L"], PART_INDEX["hand.R"])
THIGHS = (PART_INDEX["upperleg.L"], PART_INDEX["upperleg.R"])


def _drop_inserts(out, run, valid, top_open=False):
    """In place: short runs (together at most ``INSERT_MAX_M``) between two runs of one garment are a front feature
    that fills the photo's view of those bands (a print across a chest whose sides the arms hide, letters of two
    colours across a jersey), not garments of their own: they take the garment around them. A belt between a shirt
    and trousers, or a hem, is not between one garment. ``top_open``: the last run, with only bands without
    statistics above it (the torso below the shoulders), counts as between the run below and that run's garment
    continued upwards."""
    nr = int(run.max()) + 1
    bands = [np.nonzero(run == r)[0] for r in range(nr)]
    r = 1
    while r < nr:
        a = out[bands[r - 1][-1]] if len(bands[r - 1]) else None
        if a is None or not len(bands[r]) or same_garment(out[bands[r][0]][None], a[None])[0]:
            r += 1
            continue
        done = False
        for e in range(r, nr):          # runs r..e between run r-1 and run e+1 (a loop over runs: tens)
            if not len(bands[e]) or (bands[e][-1] - bands[r][0] + 1) * BIN_M > INSERT_MAX_M:
                break
            if e + 1 < nr and len(bands[e + 1]):
                c = out[bands[e + 1][0]]
            elif e + 1 == nr and top_open and e == r:   # only a single last run is open at the top
                c = a
            else:
                continue
            if same_garment(a[None], c[None])[0]:
                ks = np.concatenate(bands[r:e + 1])
                out[ks] = 0.5 * (a + c)
                run[ks] = -1
                valid[ks] = False
                r, done = e + 1, True
                break
        if not done:
            r += 1


def _fill_bands(centres, out, valid, b, seen, colours, extra=(), extra_below=np.inf, joins=()):
    """Band values where valid; elsewhere the nearest valid band's (garments meet in steps, not blends), unless the
    band's own seen colours are nearer to the valid band on its other side or, below ``extra_below``, to one of
    ``extra`` (the colours of the garments of the parts it joins, e.g. the thighs' for the hips): the band then takes
    that — the front's evidence only chooses among garments the sides show, so a print or an opening is never
    copied. ``joins``: (colour, height) of the garments of parts that join this one there, which count as valid
    bands for "nearest" (the hips, hidden behind a hand, meet the thighs' trousers at the hip joints)."""
    k = np.nonzero(valid)[0]
    res = out[k[np.argmin(np.abs(centres[:, None] - centres[k][None]), axis=1)]].copy()
    # the garments of the parts it joins count as bands at the joints' heights (the hips meet the thighs' trousers)
    for colour, level in joins:
        if not np.isfinite(level):
            continue
        nearer = ~valid & (np.abs(centres - level) < np.min(np.abs(centres[:, None] - centres[k][None]), axis=1))
        res[nearer] = colour
    for j in np.nonzero(~valid)[0]:          # a loop over a part's bands (tens), not over vertices
        mine = seen & (b == j)
        if mine.sum() < MIN_BAND_SAMPLES:
            continue
        own = np.median(colours[mine], axis=0)
        below, above = k[k < j], k[k > j]
        cands = [out[below[-1]]] if len(below) else []
        cands += [out[above[0]]] if len(above) else []
        if centres[j] < extra_below:
            cands += [np.asarray(e, dtype=np.float64) for e in extra]
        if not cands:
            continue
        res[j] = cands[int(np.argmin([np.linalg.norm(own - c) for c in cands]))]
    return res


def same_garment(colours, ref, light_ratio=None, hue_tol=None):
    """(N,) bool: ``colours`` could be ``ref`` (both (N, 3) sRGB) under other light: in log space, the shift shared by
    the three channels (shading) is under ``light_ratio`` (default ``LIGHT_RATIO``) and what differs between the
    channels under ``hue_tol`` (default ``HUE_TOL``)."""
    d = np.log(colours + GARMENT_LOG_FLOOR) - np.log(ref + GARMENT_LOG_FLOOR)
    shade = d.mean(axis=1)
    return (np.abs(shade) < np.log(light_ratio or LIGHT_RATIO)) & \
        (np.abs(d - shade[:, None]).max(axis=1) < (HUE_TOL if hue_tol is None else hue_tol))


def _sides(s, az, seen, colours, lo, nb, cap=None, outline=None, exclude=None):
    """One part's bands (module docstring, step 1): the side colour of each band, whether it has one of its own, and
    the run of one garment it belongs to (-1: none); None without seen side colours. ``cap``: bands above this
    point of the axis take the statistics of the bands below it (the torso above the shoulders: at the base of the
    neck a collar or an opening fills the view, and its sides are the shoulders' tops). ``outline``: a function of
    band centres giving the photo's colour just inside the part's outline at each (NaN where none), used instead of
    the vertices' (the head, whose sides the photo shows as its outline: hair framing a face, ears, a neck).
    ``exclude``: (colour, height) pairs: seen samples of that colour above that height are not the part's garment
    (long hair over a torso's shoulders, bare arms beside a shirt)."""
    for colour, above, hue in exclude or ():
        if not seen.any():
            break
        seen = seen.copy()
        sel = seen & (s > above)
        seen[sel] = ~same_garment(colours[sel], np.broadcast_to(colour, (int(sel.sum()), 3)), hue_tol=hue)
    if not seen.any():
        return None
    b = np.clip(((s - lo) / BIN_M).astype(np.int64), 0, nb - 1)
    centres = lo + (np.arange(nb) + 0.5) * BIN_M
    if outline is not None:
        side = np.asarray(outline(centres), dtype=np.float64)
        tot = np.where(np.isnan(side[:, 0]), 0.0, MIN_RIM_WEIGHT)
    else:
        ref = max(np.percentile(az[seen], RIM_PERCENTILE), 1.0)
        rim = np.clip((az - RIM_FROM * ref) / ((1.0 - RIM_FROM) * ref), 0.0, 1.0)
        sel = seen & (rim > 0)
        side, tot = weighted_median(b[sel], colours[sel], rim[sel], nb)
    valid = tot >= MIN_RIM_WEIGHT
    if cap is not None and (valid & (centres <= cap)).any():
        valid &= centres <= cap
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
    return b, side, valid, run


def _luma(c):
    return c @ np.array([0.2126, 0.7152, 0.0722])


def dominant_colours(verts, parts, axes, colours, seen, normals, heights=None, levels=None, hair=None,
                     head_outline=None):
    """(V, 3) dominant colour of each vertex's part at its height along the part's axis, shaded by the photo's
    light (``Matcap``; see the module docstring); with the ``Bands`` it looks up, the heights (V,) and the shading
    factors (V,). ``heights``: each vertex's position along its part's axis
    (metres; default: measured in the photo pose; the caller may measure them in the rest pose, where a waistband is
    level); ``levels``: on the same axes, "shoulders" (the torso's, default from the arms' axes in the photo pose)
    and "mouth" (the head's), and ``hair``: the colour at the top of the head, for the hair rule (not applied
    without both); ``head_outline``: the head's side colours from the photo's outline (``_sides``)."""
    from scipy.ndimage import median_filter

    s, az, _ = part_coordinates(verts, parts, axes)
    levels = dict(levels or {})
    if heights is not None:
        s = np.asarray(heights, dtype=np.float64)
    elif "shoulders" not in levels:
        # the shoulders' level on the torso's axis (the upper arms' axes start at the shoulder joints)
        arms = [PARTS.index("upperarm.L"), PARTS.index("upperarm.R")]
        levels["shoulders"] = float(part_coordinates(axes[arms, 0], np.full(2, TORSO), axes)[0].mean())
    if heights is None and "hips" not in levels:
        legs = [PART_INDEX["upperleg.L"], PART_INDEX["upperleg.R"]]
        levels["hips"] = float(part_coordinates(axes[legs, 0], np.full(2, TORSO), axes)[0].mean())
    head_levels = levels.get("mouth")
    # the face's skin: the head's seen colours facing the camera; hair that is not skin-coloured is not a garment of
    # the torso (long hair over the shoulders)
    head = np.nonzero((parts == HEAD) & seen & (az < FACE_AZ))[0]
    skin = np.median(colours[head], axis=0) if len(head) >= MIN_FACE_SAMPLES else None
    bald = hair is None or (skin is not None and same_garment(np.asarray(hair)[None], skin[None])[0])
    # what is not the torso's garment at its sides: long hair over the shoulders, and skin of the face's very hue
    # (``BARE_HUE_TOL``: bare arms hanging beside it; a skin-toned coat's hue is further off) unless the torso's own
    # front is skin-coloured (a bare chest, a skin-toned top)
    not_torso = [(hair, HAIR_FROM * levels["shoulders"], None)] if not bald and "shoulders" in levels else []
    chest = np.nonzero((parts == TORSO) & seen & (az < FACE_AZ))[0]
    if skin is not None and len(chest) >= MIN_CHEST_SAMPLES and not same_garment(
            np.median(colours[chest], axis=0)[None], skin[None])[0]:
        not_torso.append((skin, -np.inf, BARE_HUE_TOL))
    bands = {}
    pool_v, pool_p = [], []
    for p in range(len(PARTS)):
        idx = np.nonzero(parts == p)[0]
        if not len(idx):
            continue
        lo = s[idx].min()
        nb = max(1, int(np.ceil((s[idx].max() - lo) / BIN_M)) + 1)
        got = _sides(s[idx], az[idx], seen[idx], colours[idx], lo, nb, levels.get("shoulders") if p == TORSO else None,
                     head_outline if p == HEAD else None, not_torso if p == TORSO else None)
        if got is None:
            continue
        b, side, valid, run = got
        # the garment as the front shows it: seen colours of any azimuth that match their band's side colour
        pick = seen[idx] & valid[b]
        pick[pick] = same_garment(colours[idx][pick], side[b[pick]])
        bands[p] = (idx, lo, nb, b, side, valid, run, pick)
        pool_v.append(idx[pick])
        pool_p.append(np.full(int(pick.sum()), p))
    pool_v = np.concatenate(pool_v) if pool_v else np.zeros(0, np.int64)
    pool_p = np.concatenate(pool_p) if pool_p else np.zeros(0, np.int64)
    near_parts = compatible()
    prof, lit, ratios = {}, [], []
    # the legs before the torso (the hips choose among the thighs' garments), the hands last (they check theirs
    # against everything else)
    order = sorted(bands, key=lambda q: (q in HANDS, q == TORSO, q))
    for p in order:
        idx, lo, nb, b, side, valid, run, pick = bands[p]
        # each run takes the median of its own picked colours, towards the middle of the front; a run with too few
        # looks in the parts it joins for colours of its garment (the hips' trousers on the thighs)
        front = FRONT_FLOOR + np.clip(np.cos(np.radians(az[idx][pick])), 0.0, 1.0)
        nr = int(run.max()) + 1
        med, tot = weighted_median(run[b[pick]], colours[idx][pick], front, nr)
        out = side.copy()
        for r in range(nr):
            ks = np.nonzero(run == r)[0]
            if tot[r] >= MIN_FRONT_WEIGHT:
                out[ks] = med[r]
                continue
            m = near_parts[p][pool_p] & (pool_p != p)
            m[m] = same_garment(colours[pool_v[m]], np.broadcast_to(np.median(side[ks], axis=0), (int(m.sum()), 3)))
            w = FRONT_FLOOR + np.clip(np.cos(np.radians(az[pool_v[m]])), 0.0, 1.0)
            if w.sum() + tot[r] >= MIN_FRONT_WEIGHT:
                allc = np.concatenate([colours[idx][pick][run[b[pick]] == r], colours[pool_v[m]]])
                allw = np.concatenate([front[run[b[pick]] == r], w])
                out[ks] = weighted_median(np.zeros(len(allw), np.int64), allc, allw, 1)[0][0]
            elif tot[r] > 0:
                out[ks] = med[r]
        _drop_inserts(out, run, valid, top_open=p == TORSO)
        centres = lo + (np.arange(nb) + 0.5) * BIN_M
        thighs = [prof[q][1][0] for q in THIGHS if q in prof] if p == TORSO else []
        out = _fill_bands(centres, out, valid, b, seen[idx], colours[idx], thighs,
                          HIPS_BELOW * levels["shoulders"] if p == TORSO and "shoulders" in levels else np.inf,
                          [(np.mean(thighs, axis=0), levels.get("hips", np.nan))] if thighs else ())
        if nb >= 3:
            out = median_filter(out, size=(min(SMOOTH_BANDS, nb | 1), 1), mode="nearest")
        # the garment's brightness against its front colour, for the light's shading (``Matcap``)
        lit.append(idx[pick])
        ratios.append(_luma(colours[idx][pick]) / np.maximum(_luma(out[b[pick]]), 1e-4))
        if p == HEAD and head_levels is not None and hair is not None:
            # hair down to the mouth, and further down to the lowest band whose sides show the hair (long hair
            # hangs on from the head to where the photo last shows it at the sides)
            hairy = valid & same_garment(np.nan_to_num(side), np.broadcast_to(hair, side.shape))
            low = np.nonzero(hairy & (centres < head_levels))[0]
            out[centres >= (centres[low[0]] if len(low) else head_levels)] = hair
        if p in HANDS and skin is not None:
            # a hand whose colour is a garment's around it took the sleeve or the trousers it rests on (the
            # fitted hand never sits exactly on the photo's): bare hands are the face's skin
            others = np.concatenate([prof[q][1] for q in prof if q not in HANDS and q != HEAD] or [np.zeros((0, 3))])
            if len(others) and same_garment(np.repeat(out, len(others), 0), np.tile(others, (len(out), 1))).any():
                out[:] = skin
        prof[p] = (centres, out)
    bands = Bands(prof, np.median(colours[seen], axis=0) if seen.any() else np.full(3, FALLBACK_GREY))
    shade = Matcap(normals[np.concatenate(lit)], np.concatenate(ratios))(normals) if lit else np.ones(len(verts))
    return bands(parts, s) * shade[:, None], bands, s, shade


class Bands:
    """The parts' dominant colours by height (before the light's shading): ``bands(parts, s)`` at heights ``s``
    (metres along each point's part's axis, as the fill measured them) runs linearly between the band centres of one
    garment (``same_garment``: a garment's shading or colour drifting down a leg stays a gradient), and steps at the
    band edge between two garments, so a hem or a waistband stays sharp wherever it is looked up (a vertex, or a
    texel between vertices). A part without bands takes its left/right counterpart's, else ``fallback``."""

    def __init__(self, profiles, fallback):
        self.profiles = profiles          # part -> (band centres (B,), colours (B, 3))
        self.fallback = np.asarray(fallback, dtype=np.float64)

    def __call__(self, parts, s):
        parts = np.asarray(parts, dtype=np.int64)
        s = np.asarray(s, dtype=np.float64)
        mirror = mirror_part()
        out = np.empty((len(parts), 3))
        for p in np.unique(parts):             # a loop over parts (≤ 16)
            idx = np.nonzero(parts == p)[0]
            src = self.profiles.get(int(p)) or self.profiles.get(int(mirror[p]))
            if src is None:
                out[idx] = self.fallback
                continue
            centres, vals = src
            t = np.clip((s[idx] - centres[0]) / BIN_M, 0.0, len(centres) - 1.0)
            k0 = np.minimum(np.floor(t).astype(np.int64), len(centres) - 1)
            k1 = np.minimum(k0 + 1, len(centres) - 1)
            f = (t - k0)[:, None]
            a, b = vals[k0], vals[k1]
            one = same_garment(a, b)[:, None]
            out[idx] = np.where(one, (1.0 - f) * a + f * b, np.where(f < 0.5, a, b))
        return out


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


def fill_colours(verts, faces, parts, axes, colours, conf, normals, heights=None, levels=None, hair=None,
                 head_outline=None):
    """(V, 3) fill colours and the ``dominant_colours`` (dominant colour (V, 3), ``Bands``, heights, shading) with
    (V,) bool: the vertices whose colour is their label's rather than their band's (``texture_labels``):
    the fill is the seen colour where seen, elsewhere the part's dominant colour plus the faded residual of the seen
    colours around. ``colours`` are the photo's colours at the vertices (valid where ``conf`` > 0)."""
    verts = np.asarray(verts, dtype=np.float64)
    parts = np.asarray(parts, dtype=np.int64)
    seen = conf >= SEEN_CONF
    dominant = dominant_colours(verts, parts, axes, colours, seen, normals, heights, levels, hair, head_outline)
    dom, bands, s, shade = dominant
    # garments as regions (``texture_labels``): a hidden vertex whose band colour is a label that is no garment of
    # its part there (a front feature) takes a garment's colour, shaded (the head and the hands keep their rules)
    plain = np.zeros(len(verts), dtype=bool)
    got = texture_labels.label_surface(verts, faces, parts, colours, conf, seen, s,
                                       part_coordinates(verts, parts, axes)[1])
    if got is not None:
        lab, models, part_colours, garment, owner = got
        hid = np.nonzero(~seen & ~np.isin(parts, [HEAD, *HANDS]))[0]
        band = models.classify(bands(parts[hid], s[hid]))
        # a feature's band takes the garment it is a feature of there, any other the vertex's own label
        to = np.where(owner[parts[hid], band] != band, owner[parts[hid], band], lab[hid])
        want = part_colours[parts[hid], to]
        swap = (band != to) & ~garment[hid, band] & ~np.isnan(want[:, 0])
        dom = dom.copy()
        dom[hid[swap]] = want[swap] * shade[hid[swap], None]
        plain[hid[swap]] = True
    E = unique_edges(faces)
    E = E[parts[E[:, 0]] == parts[E[:, 1]]]  # the fill never crosses from one part into another
    L = laplacian(E, len(verts), 1.0 / np.maximum(np.sum((verts[E[:, 0]] - verts[E[:, 1]]) ** 2, axis=1), 1e-8))
    # only the garment's own variation (light, folds) fades into the unseen: a print, a dot or a strap at the rim is
    # not the garment's colour and carries nothing
    res = colours[seen] - dom[seen]
    res[~same_garment(colours[seen], dom[seen])] = 0.0
    res = fade_residual(L, seen, res)
    fill = np.clip(dom + res, 0.0, 1.0)
    fill[seen] = colours[seen]
    return fill, (dom, bands, s, shade, plain)

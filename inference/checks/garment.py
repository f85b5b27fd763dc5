"""Garment checks: does the character's clothing hang the way the photo's does?

Rows ``(name, value, sentence)`` for ``quality.assess`` to grade:

- ``legs_split_pct`` / ``legs_joined_pct``: along the legs (rows from the hips to the ankles where the photo's
  legs stand apart), the share of rows where the character shows a gap between the legs and the photo shows none
  (a dress made into shorts), or the reverse (trousers joined into a skirt).
- ``hem_offset_pct``: where the photo's outline first opens between the legs (a skirt's or coat's hem, or the
  crotch) against where the character's does, in % of the person's height.
- ``hip_bulge``: the rest-pose garment round the hips and thighs against the skeleton (95th percentile of the
  distance to the bones over the width between the hip joints): un-posing a hanging coat or skirt blows it out
  into a balloon round the hips.
"""

import numpy as np

from .tuning import LEG_APART_FRAC, LEG_PROBE_FRAC, MIN_LEG_ROWS

_LEGS = ((23, 25, 27), (24, 26, 28))


def _leg_x(lm, y):
    """x of each leg's hip→knee→ankle polyline at rows ``y`` (NaN where the leg does not run through a row)."""
    xs = []
    for ids in _LEGS:
        p = lm[list(ids)]
        x = np.full(len(y), np.nan)
        for a, b in ((p[0], p[1]), (p[1], p[2])):
            lo, hi = sorted((a[1], b[1]))
            t = (y - a[1]) / (b[1] - a[1]) if abs(b[1] - a[1]) > 1e-6 else np.full(len(y), np.nan)
            ok = (y >= lo) & (y <= hi) & np.isnan(x)
            x[ok] = (a[0] + t * (b[0] - a[0]))[ok]
        xs.append(x)
    return xs


def _gaps(img, rows, x0, x1):
    """Per row: whether the middle of [x0, x1] (the space between the legs) has an empty pixel."""
    out = np.zeros(len(rows), bool)
    for k, (r, a, b) in enumerate(zip(rows, x0, x1)):
        c0, c1 = int(np.floor(a)), int(np.ceil(b))
        out[k] = c1 > c0 and not img[r, max(c0, 0):min(c1, img.shape[1])].all()
    return out


def leg_gap_checks(view, landmarks2d, visibility, height_px):
    if view.mask is None or landmarks2d is None:
        return []
    vis = np.ones(33) if visibility is None else np.asarray(visibility, dtype=np.float64)
    if min(vis[i] for leg in _LEGS for i in leg) < 0.5:
        return []
    lm = view.to_raster(landmarks2d)
    top = int(np.ceil(max(lm[23, 1], lm[24, 1])))
    bottom = int(np.floor(min(lm[27, 1], lm[28, 1])))
    rows = np.arange(max(top, 0), min(bottom, view.H))
    if len(rows) < MIN_LEG_ROWS:
        return []
    xl, xr = _leg_x(lm, rows + 0.5)
    h = height_px * view.scale[1] if height_px else view.H
    apart = np.abs(xl - xr) >= LEG_APART_FRAC * h
    rows, xl, xr = rows[apart], xl[apart], xr[apart]
    if len(rows) < MIN_LEG_ROWS:
        return []
    lo, hi = np.minimum(xl, xr), np.maximum(xl, xr)
    mid, half = 0.5 * (lo + hi), 0.5 * LEG_PROBE_FRAC * (hi - lo)
    photo = _gaps(view.mask, rows, mid - half, mid + half)
    char = _gaps(view.cover, rows, mid - half, mid + half)
    split = 100.0 * float((char & ~photo).mean())
    joined = 100.0 * float((photo & ~char).mean())
    first = lambda g: rows[np.argmax(g)] if g.any() else rows[-1] + 1  # noqa: E731
    hem = 100.0 * abs(float(first(photo) - first(char))) / max(h, 1.0)
    return [
        ("legs_split_pct", round(split, 1),
         f"Garment: the character's legs stand apart where the photo's clothing joins them ({split:.0f}% of the "
         "legs' length): a dress or skirt was made into shorts or trousers. Give a mask file, or use a photo where "
         "the hem is clear."),
        ("legs_joined_pct", round(joined, 1),
         f"Garment: the character's legs are joined where the photo shows them apart ({joined:.0f}% of the legs' "
         "length): trousers were made into a skirt. Give a mask file that shows the gap between the legs."),
        ("hem_offset_pct", round(hem, 1),
         f"Garment: the character's hem (where the legs part) is {hem:.0f}% of the height away from the photo's: "
         "check the length of the skirt or coat."),
    ]


def hip_bulge_check(rest_dist, vpart, hip_width):
    """How far the rest-pose hips and thighs stand out from their bones (95th percentile), over the width between
    the hip joints: a body or trousers stay within about half to four fifths of it; a coat or skirt un-posed
    from a hanging garment balloons out to the whole width and more."""
    if not hip_width or hip_width <= 0:
        return []
    sel = np.isin(vpart, ["hips", "left thigh", "right thigh"])
    if sel.sum() < 20:
        return []
    ratio = float(np.percentile(rest_dist[sel], 95)) / hip_width
    return [("hip_bulge", round(ratio, 3),
             f"Garment: round the hips and thighs the rest pose stands out {ratio:.2f}× the hips' width from the "
             "bones: the coat or skirt was made to hang and balloons out; check its shape and length.")]

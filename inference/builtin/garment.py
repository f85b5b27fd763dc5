"""Loose lower garments (skirts, dresses, long coats) as one surface of their own: found in the photo, built as a
tube from the waist to the hem that bridges the legs, and skinned to the pelvis and both thighs.

The body surface is the fitted body displaced, so its legs are two tubes; a garment that hangs between the legs
cannot be one of them. Instead:

1. Found: below the crotch, where the fitted body's two legs (rendered in the photo pose) are seen apart, the person
   mask fills the gap between them — a skirt, a dress or a coat hangs there — over at least ``MIN_BRIDGED`` of the
   hip-to-ankle height, from the first rows where the legs part (through short stretches where they touch). Where
   the legs overlap in the view (walking, turned) the outline flaring beyond both of them from just below the hips
   says the same. Either way the garment ends in a hem: the person ends (floor length) or the outline narrows below
   it. Legs held together, or baggy trousers touching, fail one of these. A tight dress over legs that touch below
   it (hands on the hips, knees together) bridges them past its hem; its hem is then a step where the outline,
   arms left out, drops sharply with no leg left beside it (legs parting at the crotch are no hem).
2. Built: one ring of vertices per row of the photo from the waist to the hem. Each ring is an ellipse in the camera
   frame whose left and right ends project exactly onto the garment's outline in that row (the person pixels of the
   trunk, not of an arm hanging beside it) and whose depth is the legs' depth, grown in proportion to how far the
   outline flares beyond them (``GARMENT_DEPTH_RATIO``). Where an arm touches the outline (hands beside a skirt)
   the ring's end comes from the rows above and below. Open at the waist (tucked inside the hips) and at the hem.
3. Skinned: the waist follows the pelvis (``root``); lower down the weight moves onto the thighs, split by each
   vertex's side of the body with a smooth blend across the middle, so walking moves the garment without tearing
   it or stretching it through the legs.

The person pixels the garment claims are taken away from the body's legs (``owned``), so the legs stay the body's
legs underneath.
"""

from dataclasses import dataclass, field

import numpy as np

from ...rigging.body.parts import PARTS
from ...geometry.camera import project
from .tuning import (BRIDGE_FILL, BRIDGE_START_MAX, DEPTH_MARGIN, ENVELOPE_M, FLARE_FRAC, FLARE_TOL, GAP_START_FRAC,
                     GARMENT_DEPTH_RATIO, HEM_NARROWING, HEM_PROBE, HEM_PROBE_MIN_ROWS, HEM_SIDE_SHARE, HEM_STEP,
                     HEM_STEP_SPAN,
                     KNEE_FRAC, MIN_BRIDGED, MIN_GAP_PX, MIN_GARMENT_ROWS, MIN_LEG_FRAC, OPEN_FILL, PELVIS_FADE,
                     PROFILE_SMOOTH_DIV, PROFILE_SMOOTH_MIN, REST_RADIUS, ROWS, ROW_SPACING_M, SEGMENTS, SIDE_BLEND,
                     SMOOTH_K, STEP_MAX, UNSEEN_MAX, WAIST_ABOVE_FRAC, WAIST_RING_T, WAIST_TUCK)

_LEFT = tuple(PARTS.index(p) for p in ("upperleg.L", "lowerleg.L", "foot.L"))
_RIGHT = tuple(PARTS.index(p) for p in ("upperleg.R", "lowerleg.R", "foot.R"))
_ARMS = tuple(i for i, p in enumerate(PARTS) if p.split(".")[0] in ("upperarm", "lowerarm", "hand"))


@dataclass
class Garment:
    verts: np.ndarray              # (G, 3) camera frame, photo pose
    faces: np.ndarray              # (Fg, 3) into verts
    t: np.ndarray                  # (G,) 0 at the waist … 1 at the hem
    owned: np.ndarray              # (H, W) bool at the working raster: the person pixels it claims
    numbers: dict = field(default_factory=dict)


def _smooth(x, k=SMOOTH_K):
    from scipy.ndimage import uniform_filter1d

    return uniform_filter1d(np.asarray(x, dtype=np.float64), size=2 * k + 1, mode="nearest")


def _runs_from(ok, centre):
    """Per row, the contiguous run of True around column ``centre[r]`` (lo, hi inclusive), or (-1, -1)."""
    H, W = ok.shape
    lo = np.full(H, -1)
    hi = np.full(H, -1)
    for r in np.nonzero(ok.any(axis=1))[0]:          # rows only: a few hundred at most
        c = int(np.clip(centre[r], 0, W - 1))
        row = ok[r]
        if not row[c]:
            near = np.nonzero(row)[0]
            c = int(near[np.argmin(np.abs(near - c))])
        breaks = np.nonzero(~row)[0]
        left = breaks[breaks < c]
        right = breaks[breaks > c]
        lo[r] = (left.max() + 1) if len(left) else 0
        hi[r] = (right.min() - 1) if len(right) else W - 1
    return lo, hi


def _ends_in_hem(width, stop, leg_px):
    """A garment ends in a hem: the person ends there (floor length), or the outline narrows below it (baggy trousers
    that part lower down keep their width)."""
    d = max(HEM_PROBE_MIN_ROWS, int(HEM_PROBE * leg_px))
    if stop >= len(width) - d:
        return True
    above = np.median(width[max(0, stop - 2 * d):max(1, stop - d // 2)])
    below = width[stop + d // 2:stop + 2 * d]
    return not len(below) or np.median(below) < HEM_NARROWING * above


def _bridge_end(known, bridged, filled, leg_px, first_max):
    """The row where a bridge between the legs ends (its hem), or None when there is no garment's bridge: it must
    start where the legs first part, by the knees (``first_max``: that row's index), and run, through short stretches
    where they touch, for ``MIN_BRIDGED``; it ends at the first row where the legs show apart, or where they stay out
    of sight for long (legs held together under a tight dress, then feet together again lower down: two bridges, not
    one garment)."""
    first = np.nonzero(known)[0]
    if not len(first) or not bridged[first[0]] or first[0] > first_max:
        return None
    idx = np.arange(len(known))
    unseen_for = idx - np.maximum.accumulate(np.where(known, idx, -1))     # rows since the legs were last seen apart
    long_unseen = (unseen_for > UNSEEN_MAX * leg_px) & (idx > first[0])
    stop_at = np.nonzero((known & (filled < OPEN_FILL)) | long_unseen)[0]
    stop = int(stop_at[0]) if len(stop_at) else len(known)
    if stop < len(known) and not known[stop]:            # a long unseen stretch: the garment ended where it began
        stop = int(stop - unseen_for[stop] + 1)
    return stop if bridged[:stop].sum() >= MIN_BRIDGED * leg_px else None


def _flare_end(known, filled, flare, person_px, leg_px):
    """Where the legs overlap in the view there is no gap to see: a garment is then an outline reaching beyond both
    legs from the first rows below the hips, flaring to ``FLARE_FRAC`` of the height, for ``MIN_BRIDGED``, with no
    gap showing between the legs. Its end, or None."""
    ok = (flare >= -FLARE_TOL * person_px) & ~(known & (filled < OPEN_FILL))
    stop = int(np.argmin(ok)) if not ok.all() else len(ok)
    if stop < MIN_BRIDGED * leg_px or flare[:stop].max() < FLARE_FRAC * person_px:
        return None
    return stop


def _beside_arms(end, own_end):
    """One side of the garment's outline, row by row, with the rows where an arm touches it (a hand hanging beside a
    skirt or resting in front of a coat: the outline with the arm's pixels differs from the one without) taken from
    the rows above and below instead. A hanging garment's outline is smooth; the arm's would be a bulge round the
    skirt where the hands are and a pinch below them, which the rings copy as a ledge."""
    end = np.asarray(end, dtype=np.float64).copy()
    good = (end >= 0) & (end == own_end)
    if good.sum() >= 2 and not good.all():
        idx = np.arange(len(end))
        end[~good] = np.interp(idx[~good], idx[good], end[good])
    return end


def _step_end(known, filled, lo, hi, stray, leg_lo, leg_hi, leg_px, last):
    """A tight garment over legs that touch below it (hands on the hips, knees together) bridges the legs past its hem,
    so the bridge never ends in one. Its hem is then a step: where, with the legs nowhere seen apart above, the
    outline (its own, no arm) drops to ``HEM_STEP`` of its width or less within ``HEM_STEP_SPAN`` of the legs' height,
    with next to nothing of the person left outside the narrower outline (``stray``: a row's person pixels outside
    its outline; under a hem the legs touch, as one run): where the legs part below the crotch the run round their
    middle shrinks to one leg, the other leg beside it. Legs taper (thighs to knees, calves to
    ankles) far more gently over so short a span. A hem rings the garment, so the outline steps in from both sides
    (each by at least ``HEM_SIDE_SHARE`` of the drop); a raised knee or a thigh turned across the other ends on one
    side only. And a garment stands off the legs: just above its hem the outline lies beyond the fitted legs on both
    sides (its reach past them, on the nearer side, > 0 over the step's upper half), where a raised knee's
    foreshortened thigh is the legs' own outline (the fitted legs reach past it). The row just below the step, or
    None; ``lo``/``hi``: the outline's ends per row (-1 none); ``leg_lo``/``leg_hi``: the fitted legs' extent per
    row; ``last``: the lowest row a hem may be found at."""
    from numpy.lib.stride_tricks import sliding_window_view
    from scipy.ndimage import median_filter

    s = max(HEM_PROBE_MIN_ROWS, int(round(HEM_STEP_SPAN * leg_px)))
    width = np.where(lo >= 0, hi - lo, 0).astype(np.float64)
    open_rows = np.nonzero(known & (filled < OPEN_FILL))[0]
    last = min(last, int(open_rows[0]) if len(open_rows) else len(width), len(width) - s - 1)
    first = max(s, int(np.ceil(MIN_BRIDGED * leg_px)))
    if last <= first:
        return None
    w = median_filter(width, size=3, mode="nearest")       # one ragged row of the mask is no step
    a, b = (median_filter(x.astype(np.float64), size=3, mode="nearest") for x in (lo, hi))
    r = np.arange(first, last)
    drop = w[r - s] - w[r + s]
    both = np.minimum(a[r + s] - a[r - s], b[r - s] - b[r + s]) >= HEM_SIDE_SHARE * drop
    reach = np.where((lo >= 0) & (leg_hi >= 0), np.minimum(leg_lo - lo, hi - leg_hi), -1).astype(np.float64)
    off = np.median(sliding_window_view(np.pad(reach, (s, 0), mode="edge"), s), axis=1)[:len(reach)]  # rows k-s..k-1
    hit = np.nonzero((w[r + s] < HEM_STEP * w[r - s]) & (stray[r + s] < (1 - HEM_STEP) * w[r + s]) & both
                     & (off[r] > 0) & (lo[r + s] >= 0) & (lo[r - s] >= 0))[0]
    if not len(hit):
        return None
    r0 = int(r[hit[0]])
    # the hem: the steepest drop across the step
    seg = w[r0 - s:r0 + s + 1]
    return r0 - s + int(np.argmax(seg[:-1] - seg[1:])) + 1


def find_lower_garment(body_verts, joints, joint_names, labels, owner, mask, camera, person_px):
    """The loose lower garment in the photo, or None. ``labels``: the body's part index per working-raster pixel
    (-1 empty); ``owner``: body_parts.owner_map; ``mask``/``camera``: the working raster's."""
    names = list(joint_names)
    H, W = mask.shape

    def img(name):
        return project(joints[names.index(name)][None], camera)[0][0]

    hip_l, hip_r = img("upperleg01.L"), img("upperleg01.R")
    ank_l, ank_r = img("foot.L"), img("foot.R")
    y_hip = 0.5 * (hip_l[1] + hip_r[1])
    y_ank = max(ank_l[1], ank_r[1])
    leg_px = y_ank - y_hip
    if leg_px < MIN_LEG_FRAC * person_px:
        return None
    r0 = int(np.clip(np.ceil(y_hip + GAP_START_FRAC * leg_px), 0, H - 1))
    body_rows = np.nonzero(mask.any(axis=1))[0]
    r1 = int(min(H - 1, body_rows[-1] if len(body_rows) else y_ank))   # a long dress reaches past the ankles
    if r1 <= r0:
        return None
    rows = np.arange(r0, r1 + 1)
    L = np.isin(labels[rows], _LEFT)
    R = np.isin(labels[rows], _RIGHT)
    cols = np.arange(W)[None]
    has = L.any(1) & R.any(1)
    # which leg is on the image's left, row by row, and the gap between their facing edges
    lmean = np.where(L, cols, 0).sum(1) / np.maximum(L.sum(1), 1)
    rmean = np.where(R, cols, 0).sum(1) / np.maximum(R.sum(1), 1)
    left_is_L = lmean < rmean
    A = np.where(left_is_L[:, None], L, R)        # image-left leg
    B = np.where(left_is_L[:, None], R, L)
    a_edge = np.where(A, cols, -1).max(1)
    b_edge = np.where(B, cols, W).min(1)
    # person pixels of the trunk: an arm's own rendered pixels count (a hand hanging in front of a coat), the pixels
    # around an arm that only its sleeve reaches do not (the gap between an arm and the body)
    person = mask[rows] & ~(np.isin(owner[rows], _ARMS) & (labels[rows] < 0))
    # the gap: between the legs' facing edges and not covered by the body itself (the crotch is the torso's)
    between = (cols > a_edge[:, None]) & (cols < b_edge[:, None]) & (labels[rows] < 0)
    gap = np.where(has, between.sum(1), 0)
    filled = (person & between).sum(1) / np.maximum(gap, 1)
    known = has & (gap >= MIN_GAP_PX)
    bridged = known & (filled >= BRIDGE_FILL)
    # the garment's outline per row: the run of trunk person pixels around the legs' middle
    legs = L | R
    leg_lo = np.where(legs, cols, W).min(1)
    leg_hi = np.where(legs, cols, -1).max(1)
    centre = np.where(legs.any(1), 0.5 * (leg_lo + leg_hi), 0.5 * (hip_l[0] + hip_r[0]))
    lo, hi = _runs_from(person, centre)
    width = np.where(lo >= 0, hi - lo, 0).astype(np.float64)
    flare = np.where((lo >= 0) & legs.any(1), np.minimum(leg_lo - lo, hi - leg_hi), -W).astype(np.float64)
    # the outline of the trunk and legs alone: arms and hands on the hips or at the sides end in steps of their own
    own = mask[rows] & ~np.isin(owner[rows], _ARMS) & ~np.isin(labels[rows], _ARMS)
    olo, ohi = _runs_from(own, centre)
    own_stray = own.sum(1) - np.where(olo >= 0, ohi - olo + 1, 0)
    # a bridge between the legs, else (legs overlapping in the view: walking, turned) an outline flaring beyond them;
    # either must end in a hem; else a tight garment's step over legs that touch below it
    stop = None
    knee_row = int(np.searchsorted(rows, y_hip + BRIDGE_START_MAX * leg_px))
    for end in (_bridge_end(known, bridged, filled, leg_px, knee_row),
                _flare_end(known, filled, flare, person_px, leg_px)):
        if end is not None and _ends_in_hem(width, end, leg_px):
            stop = end
            break
    if stop is None:
        stop = _step_end(known, filled, olo, ohi, own_stray, leg_lo, leg_hi, leg_px,
                          int(np.searchsorted(rows, y_hip + STEP_MAX * leg_px)))
    if stop is None:
        return None
    end = stop - 1
    # a floor-length garment stops where its outline narrows sharply below the knees (the shoes under the hem), but
    # not while, above the ankles, it still fills the gap between the legs: a skirt held out by a wide stance hangs
    # lowest in the middle, its outline narrowing as its sides' hem rises with the legs
    run_max = np.maximum.accumulate(width)
    knee = np.searchsorted(rows, y_hip + KNEE_FRAC * leg_px)
    held_out = bridged & (rows < y_hip + STEP_MAX * leg_px)
    narrow = np.nonzero((np.arange(len(rows)) >= knee) & (width < HEM_NARROWING * run_max) & ~held_out)[0]
    if len(narrow) and narrow[0] - 1 < end:
        end = max(int(narrow[0]) - 1, 0)
    top = max(0, int(round(y_hip - WAIST_ABOVE_FRAC * leg_px)))
    n_rows = end + 1
    lo, hi = _beside_arms(lo[:n_rows], olo[:n_rows]), _beside_arms(hi[:n_rows], ohi[:n_rows])
    ys = np.concatenate([np.arange(top, r0), rows[:n_rows]]).astype(np.float64)
    # rows between the waist and the first garment row: the person's own outline there (hips and waist), at most as
    # wide as the first garment row. A hand on the hip hides the outline: its rendered pixels count as the person's
    # (as in the garment's rows), else the waist would pinch in at the hands and stand out as a ledge below them
    pre = r0 - top
    wrows = np.arange(top, r0)
    wperson = mask[wrows] & ~(np.isin(owner[wrows], _ARMS) & (labels[wrows] < 0))
    wlo, whi = _runs_from(wperson, np.full(pre, centre[0]))
    wlo = np.where(wlo >= 0, np.maximum(wlo, lo[0]), lo[0])
    whi = np.where(whi >= 0, np.minimum(whi, hi[0]), hi[0])
    lo_all = np.concatenate([wlo, lo[:n_rows]]).astype(np.float64)
    hi_all = np.concatenate([whi, hi[:n_rows]]).astype(np.float64)
    valid = (lo_all >= 0) & (hi_all >= lo_all)
    if valid.sum() < MIN_GARMENT_ROWS:
        return None
    ys, lo_all, hi_all = ys[valid], lo_all[valid], hi_all[valid]
    owned = np.zeros((H, W), bool)
    rr = ys[pre:].astype(np.int64) if pre < len(ys) else np.zeros(0, np.int64)
    for k, r in enumerate(rr):
        owned[r, int(lo_all[pre + k]):int(hi_all[pre + k]) + 1] = True
    owned &= mask & ~np.isin(owner, _ARMS) & ~np.isin(labels, _ARMS)
    return dict(ys=ys, lo=lo_all, hi=hi_all, owned=owned, y_hip=y_hip, leg_px=leg_px,
                numbers={"garment_rows": int(n_rows), "garment_bridged_rows": int(bridged[:n_rows].sum()),
                         "garment_hem_frac": float((ys[-1] - y_hip) / leg_px)})


def build_garment(found, body_verts, vparts, camera):
    """The garment mesh (camera frame) for ``find_lower_garment``'s result over the body in the photo pose."""
    f, cx, cy = camera["focal_px"], camera["cx"], camera["cy"]
    ys, lo, hi = found["ys"], found["lo"], found["hi"]
    uvb, db = project(body_verts, camera)
    # the legs' depth (feet point forwards and would make a hem bulge)
    lower = np.isin(vparts, [PARTS.index(p) for p in ("upperleg.L", "lowerleg.L", "upperleg.R", "lowerleg.R",
                                                      "torso")])
    # the legs' depth and width in every photo row of the garment (rows no leg vertex falls in are interpolated)
    rows = np.floor(uvb[lower, 1])
    k = np.clip(np.searchsorted(ys, rows), 0, len(ys) - 1)
    hit = ys[k] == rows
    k, d, u = k[hit], db[lower][hit], uvb[lower, 0][hit]
    stats = []
    for vals, fn, init in ((d, np.minimum, np.inf), (d, np.maximum, -np.inf), (u, np.minimum, np.inf),
                           (u, np.maximum, -np.inf)):
        out = np.full(len(ys), init)
        fn.at(out, k, vals)
        stats.append(out)
    dmin, dmax, umin, umax = stats
    have = np.isfinite(dmin)
    if not have.any():
        return None
    dmin, dmax, umin, umax = (np.interp(ys, ys[have], x[have]) for x in (dmin, dmax, umin, umax))
    # a row's extremes depend on which vertices happen to fall in it (they are 2-3 cm apart): take them over a
    # window of that size, so the legs' depth and width are an envelope, not a ripple the rings would copy
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    env = 2 * max(1, int(round(0.5 * ENVELOPE_M * f / max(float(np.median(dmin)), 1e-3)))) + 1
    dmin, umin = (minimum_filter1d(x, env, mode="nearest") for x in (dmin, umin))
    dmax, umax = (maximum_filter1d(x, env, mode="nearest") for x in (dmax, umax))
    w = max(PROFILE_SMOOTH_MIN, len(ys) // PROFILE_SMOOTH_DIV)
    zc = _smooth(0.5 * (dmin + dmax), w)
    rz = _smooth(0.5 * (dmax - dmin), w) + DEPTH_MARGIN
    rx_leg = _smooth(0.5 * (umax - umin), w) * zc / f
    xl = (_smooth(lo) - 0.5 - cx) * zc / f               # pixel edges: the run lo..hi covers [lo, hi + 1)
    xr = (_smooth(hi) + 1.5 - cx) * zc / f
    xc, rx = 0.5 * (xl + xr), 0.5 * (xr - xl)
    rz = rz + GARMENT_DEPTH_RATIO * np.maximum(rx - rx_leg, 0.0)
    Y = (cy - (ys + 0.5)) * zc / f
    # rings spaced evenly along the profile (height and radius together): dense where the garment flares fast
    arc = np.concatenate([[0.0], np.cumsum(np.sqrt(np.diff(Y) ** 2 + np.diff(rx) ** 2 + np.diff(rz) ** 2))])
    n = max(ROWS, int(np.ceil(arc[-1] / ROW_SPACING_M)) + 1)
    sq = np.linspace(0.0, arc[-1], n)
    tq = np.interp(sq, arc, (ys - ys[0]) / max(ys[-1] - ys[0], 1.0))
    yq = np.interp(sq, arc, ys + 0.5)
    xc, rx, zc, rz = (np.interp(sq, arc, x) for x in (xc, rx, zc, rz))
    # the waist ring tucks inside the hips, easing out smoothly over the band (a step would be a ledge round it)
    e = np.clip(tq / WAIST_RING_T, 0.0, 1.0)
    tuck = WAIST_TUCK + (1.0 - WAIST_TUCK) * e * e * (3 - 2 * e)
    rx, rz = rx * tuck, rz * tuck
    a = np.linspace(0.0, 2 * np.pi, SEGMENTS, endpoint=False)
    # each ring lies in the plane through the camera and its photo row; its left and right ends at the legs' depth
    X = xc[:, None] + rx[:, None] * np.cos(a)[None]
    D = zc[:, None] + rz[:, None] * np.sin(a)[None]
    verts = np.stack([X, (cy - yq)[:, None] * D / f, -D], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(SEGMENTS), indexing="ij")
    v00 = i * SEGMENTS + j
    v01 = i * SEGMENTS + (j + 1) % SEGMENTS
    v10, v11 = v00 + SEGMENTS, v01 + SEGMENTS
    faces = np.concatenate([np.stack([v00, v11, v10], -1).reshape(-1, 3),
                            np.stack([v00, v01, v11], -1).reshape(-1, 3)])
    # outward-facing: normals point away from each ring's centre
    tri = verts[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ring_c = np.stack([xc, (cy - yq) * zc / f, -zc], -1)[i.ravel().repeat(1)]
    ring_c = np.concatenate([ring_c, ring_c])
    if np.einsum("fc,fc->f", nrm, tri.mean(1) - ring_c).mean() < 0:
        faces = faces[:, ::-1].copy()
    t = np.repeat(tq, SEGMENTS)
    return Garment(verts=verts, faces=faces.astype(np.int64), t=t, owned=found["owned"],
                   numbers=dict(found["numbers"], garment_vertices=int(len(verts))))


def garment_weights(garment, joints, joint_names):
    """Dense skinning weights (G×J) for the garment: the pelvis (``root``) at the waist, fading onto the thighs
    (``upperleg01``), split left/right by each vertex's side of the hips with a smooth blend across the middle."""
    names = list(joint_names)
    J = len(names)
    root, tl, tr = names.index("root"), names.index("upperleg01.L"), names.index("upperleg01.R")
    hl, hr = joints[tl], joints[tr]
    axis = hl - hr
    half = 0.5 * np.linalg.norm(axis)
    axis = axis / max(2 * half, 1e-9)
    mid = 0.5 * (hl + hr)
    s = (garment.verts - mid) @ axis / max(half, 1e-9)          # -1 at the right hip, +1 at the left
    a = np.clip(0.5 + 0.5 * s / SIDE_BLEND, 0.0, 1.0)
    a = a * a * (3 - 2 * a)
    p = np.clip(garment.t / PELVIS_FADE, 0.0, 1.0)
    p = 1.0 - p * p * (3 - 2 * p)
    W = np.zeros((len(garment.verts), J))
    W[:, root] = p
    W[:, tl] = (1 - p) * a
    W[:, tr] = (1 - p) * (1 - a)
    return W


def relax_rest(rest_verts, rest_joints, joint_names):
    """The garment hanging in the rest pose: its distance from the vertical axis between the hips eases off smoothly
    above ``REST_RADIUS[0]`` and never exceeds ``REST_RADIUS[1]`` (a twirl's momentary flare in the photo would
    otherwise stand out stiffly from the legs in every animation)."""
    names = list(joint_names)
    mid = 0.5 * (rest_joints[names.index("upperleg01.L")] + rest_joints[names.index("upperleg01.R")])
    d = rest_verts[:, [0, 2]] - mid[[0, 2]]
    rho = np.linalg.norm(d, axis=1)
    r0, r1 = REST_RADIUS
    eased = np.where(rho > r0, r0 + (r1 - r0) * np.tanh((rho - r0) / (r1 - r0)), rho)
    out = rest_verts.copy()
    out[:, [0, 2]] = mid[[0, 2]] + d * (eased / np.maximum(rho, 1e-12))[:, None]
    return out

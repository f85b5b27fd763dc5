"""Texture and face checks: what a person sees on the character's surface, measured against the photo.

Each check returns ``(name, value, sentence)`` rows for ``quality.assess`` to grade (limits in ``tuning.LIMITS``):

- ``back_colour_pct``: the share of the surface the photo does not show (the filled-in back and sides) whose
  colour matches nothing the photo shows on the same body part: bands and patches of another garment's colour, a
  shoe's colour on a shin, jeans blue on a shirt's hem.
- ``back_excess_pct``: the share of the back and sides in a colour the part's back shows far more of than its
  front: a trim's colour spread into a band, a patch of shadow, a held bag's colours on a coat's hem.
- ``foreign_colour_pct``: the share of the whole surface whose colour is nowhere in the person's pixels.
- ``front_colour_de``: on the surface the photo shows, the texture against the photo at the same place (median
  ΔE of the worst body part): a shadow brightened into an orange arm, a stage light's tint removed unevenly.
- ``face_colour_de``: on the face's skin, the texture's median shift from the photo against the body's: a ghostly,
  smeared, much darker or greyer face than the photo's.
- ``skin_hue_off_deg``: how far the photo's face colour is from the hue of skin (Lab hue ~50°): coloured stage
  light tints the whole character, skin included.
"""

import numpy as np

from .tuning import (COLOUR_DE, EXCESS_DE, EXCESS_FLOOR, EXCESS_RATIO, FACE_DISC, FOREIGN_DE, MIN_SEEN_FACES,
                     PALETTE_MIN_SHARE, PALETTE_SAMPLES, SKIN_HUE_DEG)


def _subsample(ref):
    """An even subsample of a palette: its colours, not every pixel or face."""
    if len(ref) > PALETTE_SAMPLES:
        ref = ref[np.linspace(0, len(ref) - 1, PALETTE_SAMPLES).astype(np.int64)]
    return ref


def _k(n):
    """How many palette entries must match a colour for it to count as shown: ``PALETTE_MIN_SHARE``, at least 3."""
    return int(min(n, max(3, np.ceil(PALETTE_MIN_SHARE * n))))


def _off_palettes(refs, query, which, limit):
    """Per query colour: True when fewer than ``_k`` entries of its palette ``refs[which]`` lie within ``limit`` ΔE
    of it, so one stray entry (a face seen at a grazing angle on the silhouette's edge, a few pixels of background
    in the mask) does not make a colour "shown". All palettes in one k-d tree: each gets its own far-off fourth
    coordinate, and the search is bounded by ``limit``, so a neighbour from another palette is never found."""
    from scipy.spatial import cKDTree

    refs = [_subsample(r) for r in refs]
    ks = np.array([_k(len(r)) for r in refs])
    sep = 4.0 * limit + 1000.0
    tree = cKDTree(np.vstack([np.column_stack([r, np.full(len(r), i * sep)]) for i, r in enumerate(refs)]))
    # colours within a unit of ΔE are one colour (the limit is tens of units): each is looked up once
    g = np.round(query).astype(np.int64) + 256
    key = ((np.asarray(which, np.int64) * 512 + g[:, 0]) * 512 + g[:, 1]) * 512 + g[:, 2]
    key, first, back = np.unique(key, return_index=True, return_inverse=True)
    q = np.column_stack([np.round(query[first]), np.asarray(which)[first] * sep])
    d = tree.query(q, k=int(ks.max()), distance_upper_bound=limit)[0].reshape(len(q), -1)
    return ~np.isfinite(d[np.arange(len(q)), ks[np.asarray(which)[first]] - 1])[back.ravel()]


def _share(area, bad, among):
    total = float(area[among].sum())
    return 100.0 * float(area[bad & among].sum()) / total if total > 0 else 0.0


def _back_excess(lab, pidx, names, seen, area):
    """The share of the back and sides (area, %) whose colour the back of its part shows more than
    ``EXCESS_RATIO`` times as often as the part's front (the share of each side's colours within ``EXCESS_DE``):
    a back may lack a front-only print, but a band of trim colour, a patch of shadow or of a held bag fills more
    of the back than the front ever showed. Lightness counts half (the back is shaded by the rest-pose light).
    Returns (pct, the part with most of it)."""
    from scipy.spatial import cKDTree

    unseen = ~seen
    scale = np.array([0.5, 1.0, 1.0])
    bad_area = np.zeros(len(names))
    total = 0.0
    for i in range(len(names)):
        f, b = seen & (pidx == i), np.flatnonzero(unseen & (pidx == i))
        # the back of the head is hair, which the face shows little of
        if names[i] == "head" or f.sum() < MIN_SEEN_FACES or len(b) < MIN_SEEN_FACES:
            continue
        front = _subsample(lab[f] * scale)
        b = _subsample(b)
        back = lab[b] * scale
        share_f = cKDTree(front).query_ball_point(back, EXCESS_DE, return_length=True) / len(front)
        share_b = cKDTree(back).query_ball_point(back, EXCESS_DE, return_length=True) / len(back)
        bad = share_b > EXCESS_RATIO * share_f + EXCESS_FLOOR
        # the subsample stands for the part's whole back, in area
        w = area[unseen & (pidx == i)].sum() / max(area[b].sum(), 1e-12)
        bad_area[i] = w * area[b][bad].sum()
        total += float(area[unseen & (pidx == i)].sum())
    if total <= 0:
        return 0.0, None
    return 100.0 * float(bad_area.sum()) / total, names[int(np.argmax(bad_area))]


def texture_checks(view, phrase, landmarks2d=None, visibility=None):
    """Rows for the texture checks; ``phrase(parts_array)`` names the parts most affected. The face's colour is
    measured on the face's skin (the disc of ``face_disc``), not the whole head: hair is not face."""
    rows = []
    lab, part, seen, area = view.tex_lab, view.fpart, view.seen, view.area
    if lab is None or not seen.any():
        return rows
    unseen = ~seen
    # each part's own seen colours are its palette; a part the photo shows too little of takes the whole front's
    names, pidx = np.unique(part, return_inverse=True)
    n_seen = np.bincount(pidx[seen], minlength=len(names))
    refs = [lab[seen]] + [lab[seen & (pidx == i)] if n_seen[i] >= MIN_SEEN_FACES else np.zeros((0, 3))
                          for i in range(len(names))]
    which = np.where(n_seen[pidx] >= MIN_SEEN_FACES, pidx + 1, 0)[unseen]
    means = np.array([r.mean(axis=0) if len(r) else np.full(3, np.inf) for r in refs])
    # a fill may average a part's colours (stripes): that mean is fine too
    far_from_mean = np.linalg.norm(lab[unseen] - means[which], axis=1) > COLOUR_DE
    off = np.zeros(len(lab), bool)
    off[unseen] = far_from_mean & _off_palettes(refs, lab[unseen], which, COLOUR_DE)
    pct = _share(area, off, unseen)
    xpct, xpart = _back_excess(lab, pidx, names, seen, area)
    rows.append(("back_colour_pct", round(pct, 2),
                 f"Texture: {pct:.0f}% of the back and sides, most on {phrase(part[off])}, is a colour the photo "
                 "shows nowhere on that part (bands or patches of another garment's or object's colour). Paint "
                 "over it, or use a photo where the person stands clear of objects."))
    rows.append(("back_excess_pct", round(xpct, 2),
                 f"Texture: {xpct:.0f}% of the back and sides, most on the {xpart}, is in a colour that part's "
                 "front shows far less of (a band or patch the fill spread from a trim, a belt, a shadow or a held "
                 "object). Paint over it, or use a photo where the person stands clear of objects."))
    if view.photo_lab is not None and view.mask is not None and view.mask.any():
        palette = view.photo_lab_img[view.mask]
        foreign = _off_palettes([palette], lab, np.zeros(len(lab), np.int64), FOREIGN_DE)
        fpct = _share(area, foreign, np.ones(len(lab), bool))
        rows.append(("foreign_colour_pct", round(fpct, 2),
                     f"Texture: {fpct:.1f}% of the surface, most on {phrase(part[foreign])}, is a colour found "
                     "nowhere on the person in the photo. Paint over it, or try a photo in even light."))
        inside = seen & view.mask_at_faces
        de = np.linalg.norm(lab - view.photo_lab, axis=1)
        worst, worst_part = 0.0, None
        n_in = np.bincount(pidx[inside], minlength=len(names))
        for i in np.flatnonzero(n_in >= MIN_SEEN_FACES):
            if names[i] == "head":
                continue
            m = float(np.median(de[inside & (pidx == i)]))
            if m > worst:
                worst, worst_part = m, names[i]
        if worst_part is not None:
            rows.append(("front_colour_de", round(worst, 2),
                         f"Texture: the {worst_part} differs in colour from the photo (median ΔE {worst:.0f}): a "
                         "shadow or light was corrected unevenly. Try a photo in even light, or repaint that part."))
        disc = face_disc(view, landmarks2d, visibility)
        head = np.zeros(len(lab), bool)
        if disc is not None:
            centre, r = disc
            head = inside & (part == "head") & (((view.centre_uv - centre) ** 2).sum(axis=1) <= r * r)
        if head.sum() >= MIN_SEEN_FACES:
            # the face's systematic shift from the photo (median of texture − photo) against the body's: a colour
            # correction applied to the whole character cancels, a face corrected apart from it does not
            diff = lab - view.photo_lab
            body = inside & (part != "head")
            shift = np.median(diff[head], axis=0) - (np.median(diff[body], axis=0) if body.sum() >= MIN_SEEN_FACES
                                                      else 0.0)
            fde = float(np.linalg.norm(shift))
            how = "darker" if shift[0] < 0 else "paler"
            rows.append(("face_colour_de", round(fde, 2),
                         f"Face: the face's texture is {how} and off in colour against the photo, unlike the rest "
                         f"of the body (ΔE {fde:.0f}): ghostly, smeared or shadowed. Use a photo with the face lit "
                         "evenly and unhidden, or repaint the face."))
    return rows


def face_disc(view, landmarks2d, visibility):
    """(centre, radius) in raster pixels of the face's skin: a disc between the nose and the mouth; None when the
    photo does not show the face."""
    if landmarks2d is None:
        return None
    vis = np.ones(33) if visibility is None else np.asarray(visibility, dtype=np.float64)
    if vis[0] < 0.5 or min(vis[9], vis[10]) < 0.5:
        return None
    lm = view.to_raster(landmarks2d)
    eyes, mouth = 0.5 * (lm[2] + lm[5]), 0.5 * (lm[9] + lm[10])
    return 0.5 * (lm[0] + mouth), max(FACE_DISC * float(np.linalg.norm(eyes - mouth)), 1.0)


def skin_hue_check(view, landmarks2d, visibility):
    """The photo's skin hue on the face (a disc between the nose and the mouth): None when the face is not seen."""
    disc = None if view.photo_lab is None else face_disc(view, landmarks2d, visibility)
    if disc is None:
        return []
    centre, r = disc
    yy, xx = np.mgrid[0:view.H, 0:view.W]
    disc = (xx + 0.5 - centre[0]) ** 2 + (yy + 0.5 - centre[1]) ** 2 <= r * r
    if view.mask is not None:
        disc &= view.mask
    if disc.sum() < 3:
        return []
    a, b = np.median(view.photo_lab_img[disc][:, 1:], axis=0)
    hue = float(np.degrees(np.arctan2(b, a)))
    off = abs(hue - SKIN_HUE_DEG)
    return [("skin_hue_off_deg", round(off, 1),
             f"Photo: the skin on the face has a hue of {hue:.0f}° (skin is near {SKIN_HUE_DEG:.0f}°): coloured "
             "light tints the whole character, skin included. Use a photo in white light, or correct the "
             "texture's colour.")]

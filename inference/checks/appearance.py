"""Texture and face checks: what a person sees on the character's surface, measured against the photo.

Each check returns ``(name, value, sentence)`` rows for ``quality.assess`` to grade (limits in ``tuning.LIMITS``):

- ``back_colour_pct``: the share of the surface the photo does not show (the filled-in back and sides) whose
  colour matches nothing the photo shows on the same body part: bands and patches of another garment's colour, a
  shoe's colour on a shin, jeans blue on a shirt's hem.
- ``foreign_colour_pct``: the share of the whole surface whose colour is nowhere in the person's pixels.
- ``front_colour_de``: on the surface the photo shows, the texture against the photo at the same place (median
  ΔE of the worst body part): a shadow brightened into an orange arm, a stage light's tint removed unevenly.
- ``face_colour_de``: the same on the face: a ghostly, smeared, much darker or greyer face than the photo's.
- ``skin_hue_off_deg``: how far the photo's face colour is from the hue of skin (Lab hue ~50°): coloured stage
  light tints the whole character, skin included.
"""

import numpy as np

from .tuning import (COLOUR_DE, FOREIGN_DE, MIN_SEEN_FACES, PALETTE_SAMPLES, SKIN_HUE_DEG, FACE_DISC)


def _nearest_distance(ref, query):
    from scipy.spatial import cKDTree

    if len(ref) > PALETTE_SAMPLES:  # an even subsample: the palette, not every pixel
        ref = ref[np.linspace(0, len(ref) - 1, PALETTE_SAMPLES).astype(np.int64)]
    return cKDTree(ref).query(query)[0]


def _share(area, bad, among):
    total = float(area[among].sum())
    return 100.0 * float(area[bad & among].sum()) / total if total > 0 else 0.0


def texture_checks(view, phrase):
    """Rows for the texture checks; ``phrase(parts_array)`` names the parts most affected."""
    rows = []
    lab, part, seen, area = view.tex_lab, view.fpart, view.seen, view.area
    if lab is None or not seen.any():
        return rows
    unseen = ~seen
    off = np.zeros(len(lab), bool)
    for p in np.unique(part[unseen]):
        u = unseen & (part == p)
        s = seen & (part == p)
        ref = lab[s] if s.sum() >= MIN_SEEN_FACES else lab[seen]
        ref = np.vstack([ref, ref.mean(axis=0)])  # a fill may average a part's colours (stripes): that is fine
        off[u] = _nearest_distance(ref, lab[u]) > COLOUR_DE
    pct = _share(area, off, unseen)
    rows.append(("back_colour_pct", round(pct, 2),
                 f"Texture: {pct:.0f}% of the back and sides, most on {phrase(part[off])}, is a colour the photo "
                 "shows nowhere on that part (bands or patches of another garment's or object's colour). Paint "
                 "over it, or use a photo where the person stands clear of objects."))
    if view.photo_lab is not None and view.mask is not None and view.mask.any():
        palette = view.photo_lab_img[view.mask]
        foreign = _nearest_distance(palette, lab) > FOREIGN_DE
        fpct = _share(area, foreign, np.ones(len(lab), bool))
        rows.append(("foreign_colour_pct", round(fpct, 2),
                     f"Texture: {fpct:.1f}% of the surface, most on {phrase(part[foreign])}, is a colour found "
                     "nowhere on the person in the photo. Paint over it, or try a photo in even light."))
        inside = seen & view.mask_at_faces
        de = np.linalg.norm(lab - view.photo_lab, axis=1)
        worst, worst_part = 0.0, None
        for p in np.unique(part[inside]):
            sel = inside & (part == p)
            if p == "head" or sel.sum() < MIN_SEEN_FACES:
                continue
            m = float(np.median(de[sel]))
            if m > worst:
                worst, worst_part = m, p
        if worst_part is not None:
            rows.append(("front_colour_de", round(worst, 2),
                         f"Texture: the {worst_part} differs in colour from the photo (median ΔE {worst:.0f}): a "
                         "shadow or light was corrected unevenly. Try a photo in even light, or repaint that part."))
        head = inside & (part == "head")
        if head.sum() >= MIN_SEEN_FACES:
            fde = float(np.median(de[head]))
            dl = float(np.median(lab[head, 0] - view.photo_lab[head, 0]))
            how = "darker" if dl < 0 else "paler"
            rows.append(("face_colour_de", round(fde, 2),
                         f"Face: the face's texture is {how} and off in colour against the photo (median ΔE "
                         f"{fde:.0f}): ghostly, smeared or shadowed. Use a photo with the face lit evenly and "
                         "unhidden, or repaint the face."))
    return rows


def skin_hue_check(view, landmarks2d, visibility):
    """The photo's skin hue on the face (a disc between the nose and the mouth): None when the face is not seen."""
    if view.photo_lab is None or landmarks2d is None:
        return []
    vis = np.ones(33) if visibility is None else np.asarray(visibility, dtype=np.float64)
    if vis[0] < 0.5 or min(vis[9], vis[10]) < 0.5:
        return []
    lm = view.to_raster(landmarks2d)
    eyes, mouth = 0.5 * (lm[2] + lm[5]), 0.5 * (lm[9] + lm[10])
    centre = 0.5 * (lm[0] + mouth)
    r = max(FACE_DISC * float(np.linalg.norm(eyes - mouth)), 1.0)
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

"""What a person mask and the landmarks say about the framing: the main region and its box, how many people
a user mask holds, whether a user mask covers the person found, and which body parts lie outside the frame."""

import numpy as np

from . import blazepose as bp
from .tuning import (COVER_GROW, COVER_MIN, COVER_MIN_LANDMARKS, FRAMING_MASK_SIDE, MIN_COMPONENT_FRAC,
                     OUTSIDE_MARGIN, VISIBLE_MIN)


def largest_component(mask):
    from scipy import ndimage

    labels, n = ndimage.label(mask)
    if n <= 1:
        return mask, n
    sizes = np.bincount(labels.ravel())[1:]
    return labels == (int(np.argmax(sizes)) + 1), n


def bbox(mask):
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def mask_components(mask, min_frac=MIN_COMPONENT_FRAC):
    """Number of connected regions in a user mask at least min_frac the size of the largest."""
    from scipy import ndimage

    small = mask[:: max(1, max(mask.shape) // FRAMING_MASK_SIDE), :: max(1, max(mask.shape) // FRAMING_MASK_SIDE)]
    labels, n = ndimage.label(small)
    if n <= 1:
        return n
    sizes = np.bincount(labels.ravel())[1:]
    return int((sizes >= min_frac * sizes.max()).sum())


# (landmarks from the body outwards, phrases for "everything from that landmark on") per limb; a part counts as
# outside when its landmarks lie beyond the frame by more than OUTSIDE_MARGIN of the person's height
_LEG = ((("hip",), "leg"), (("knee",), "leg from the knee down"), (("ankle",), "leg below the knee"),
        (("heel", "foot_index"), "foot"))
_ARM = ((("shoulder",), "arm"), (("elbow",), "arm from the elbow down"), (("wrist",), "hand"))
_BODY_LANDMARKS = (0, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)


def _outside(xy, size, margin):
    W, H = size
    return (xy[:, 0] < -margin) | (xy[:, 0] > W + margin) | (xy[:, 1] < -margin) | (xy[:, 1] > H + margin)


def outside_parts(landmarks2d, size, height_px):
    """Body parts beyond the frame (phrases like "the legs below the knees", "the left hand", "the head")."""
    names = bp.LANDMARK_NAMES
    out = _outside(np.asarray(landmarks2d, dtype=np.float64), size, OUTSIDE_MARGIN * max(height_px, 1.0))
    cut = {}
    for limb, chain in (("leg", _LEG), ("arm", _ARM)):
        for side in ("left", "right"):
            for words, phrase in chain:
                ids = [i for i, n in enumerate(names) if n.startswith(side + "_") and any(w in n for w in words)]
                # a foot counts as outside when its heel or its toes are (the last link of the chain)
                if out[ids].all() or (words == ("heel", "foot_index") and out[ids].any()):
                    cut[(limb, side)] = phrase
                    break
    parts = []
    if out[[i for i, n in enumerate(names) if n in ("nose", "left_eye", "right_eye")]].all():
        parts.append("the head")
    for limb in ("leg", "arm"):
        left, right = cut.get((limb, "left")), cut.get((limb, "right"))
        if left and left == right:  # both sides alike: "the legs below the knees"
            head, _, rest = left.partition(" ")
            plural = {"leg": "legs", "arm": "arms", "foot": "feet", "hand": "hands"}[head]
            rest = rest.replace("the knee", "the knees").replace("the elbow", "the elbows")
            parts.append(f"the {plural} {rest}".strip())
        else:
            parts += [f"the {side} {cut[(limb, side)]}" for side in ("left", "right") if cut.get((limb, side))]
    return parts


def user_mask_problem(mask, landmarks2d, visibility, size):
    """Why a mask from the photo's alpha or a mask file does not cover the person found, or None."""
    from scipy import ndimage

    xy = np.asarray(landmarks2d, dtype=np.float64)[list(_BODY_LANDMARKS)]
    vis = np.asarray(visibility)[list(_BODY_LANDMARKS)]
    keep = (vis >= VISIBLE_MIN) & ~_outside(xy, size, 0.0)
    if keep.sum() < COVER_MIN_LANDMARKS:
        return None  # too little of the person is clearly seen to judge the mask
    step = max(1, int(np.ceil(max(mask.shape) / FRAMING_MASK_SIDE)))
    small = mask[::step, ::step]
    # a landmark a little outside a tight mask (a wrist at the outline) still counts
    grown = ndimage.binary_dilation(small, iterations=max(1, int(COVER_GROW * max(small.shape))))
    ij = np.clip((xy[keep][:, ::-1] / step).astype(np.int64), 0, np.array(small.shape) - 1)
    inside = grown[ij[:, 0], ij[:, 1]]
    if inside.mean() >= COVER_MIN:
        return None
    return f"it does not cover the person found (only {int(inside.sum())} of {int(keep.sum())} clearly visible body " \
           "landmarks fall inside it)"

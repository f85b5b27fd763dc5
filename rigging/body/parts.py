"""Anny's vertices grouped into the body parts a person-sized reconstruction reasons about (head, torso, upper
arms, lower arms, hands, upper legs, lower legs, feet; named like the MPFB2 bones), and the photo's person pixels
shared out among them.

A part is the group of the bone that dominates a vertex's skinning weights. ``owner_map`` says which part each
person pixel belongs to, from the fitted body rendered in the photo pose: the part seen front-most at a pixel owns
it; a person pixel the body does not cover (clothes, hair) goes to the nearest part that can plausibly reach it —
sleeves and hair only a little way (``REACH``), the trunk (torso, thighs, shins) as far as a coat or skirt hangs.
So a torso never grows into the arm lying across it, and an arm never grows into the coat beside it.
"""

import numpy as np

PARTS = ("head", "torso", "upperarm.L", "lowerarm.L", "hand.L", "upperarm.R", "lowerarm.R", "hand.R",
         "upperleg.L", "lowerleg.L", "foot.L", "upperleg.R", "lowerleg.R", "foot.R")
PART_INDEX = {p: i for i, p in enumerate(PARTS)}
HEAD, TORSO = PART_INDEX["head"], PART_INDEX["torso"]
# how far beyond its own rendered pixels a part may claim person pixels, as a fraction of the person's height
REACH = {"head": 0.1, "torso": 0.25, "upperarm": 0.04, "lowerarm": 0.04, "hand": 0.015, "upperleg": 0.25,
         "lowerleg": 0.25, "foot": 0.03}
TRUNK = ("torso", "upperleg", "lowerleg")

# bone-name prefix → part (the side suffix .L/.R is kept from the bone); anything else is the torso
_BONE_PART = (("neck", "head"), ("head", "head"), ("eye", "head"), ("jaw", "head"),
              ("upperarm", "upperarm"), ("lowerarm", "lowerarm"), ("wrist", "hand"), ("finger", "hand"),
              ("metacarpal", "hand"), ("upperleg", "upperleg"), ("lowerleg", "lowerleg"), ("foot", "foot"),
              ("toe", "foot"))


def part_of_bone(name):
    """The part (one of PARTS) a bone belongs to; spine, clavicle, shoulder, pelvis and root are the torso."""
    base, _, side = name.partition(".")
    for prefix, part in _BONE_PART:
        if base.startswith(prefix):
            return part if part == "head" else f"{part}.{side.upper()}"
    return "torso"


def bone_parts(joint_names):
    """(J,) part index of every bone, by its name."""
    return np.array([PART_INDEX[part_of_bone(n)] for n in joint_names], dtype=np.int64)


def vertex_parts(model):
    """Part index (into PARTS) of every vertex of ``model``, by its dominant bone."""
    return bone_parts(model.joint_names)[np.asarray(model.weights).argmax(axis=1)]


def part_reach(part):
    return REACH[PARTS[part].split(".")[0]]


def is_trunk(part):
    return PARTS[part].split(".")[0] in TRUNK


def owner_map(face_id, face_parts, mask, person_px):
    """Part index per pixel (-1: nobody's) for a person ``mask`` (H×W bool), from the body's raster ``face_id``
    (H×W, -1 = empty) and each face's part. Pixels outside the mask are nobody's."""
    from scipy.ndimage import distance_transform_edt

    covered = face_id >= 0
    owner = np.full(mask.shape, -1, np.int32)
    owner[covered] = face_parts[face_id[covered]]
    owner[~mask] = -1
    free = mask & ~covered
    if not free.any() or not covered.any():
        return owner
    # nearest part of any kind, and the nearest trunk part (for pixels a limb cannot reach)
    dist, (ri, ci) = distance_transform_edt(~covered, return_indices=True)
    near = face_parts[face_id[ri, ci]]
    reach = np.array([part_reach(p) for p in range(len(PARTS))]) * person_px
    ok = dist <= reach[near]
    trunk_faces = np.isin(face_parts, [p for p in range(len(PARTS)) if is_trunk(p)])
    trunk_cov = covered & trunk_faces[np.maximum(face_id, 0)]
    take = free & ok
    owner[take] = near[take]
    rest = free & ~ok
    if rest.any() and trunk_cov.any():
        dist_t, (rt, ct) = distance_transform_edt(~trunk_cov, return_indices=True)
        near_t = face_parts[face_id[rt, ct]]
        ok_t = rest & (dist_t <= reach[near_t])
        owner[ok_t] = near_t[ok_t]
    return owner

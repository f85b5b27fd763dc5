"""After the surface step: the limbs re-posed so the pose, not vertex offsets, explains where the silhouette-shaped
surface put them. Each limb segment (thigh, shin, foot, upper arm, forearm, hand; parents first) turns about its
joint by the weighted Kabsch rotation carrying its body vertices onto the surface's, loose-garment growth
down-weighted, at most ``LIMB_MAX_DEG``. Left to the surface as offsets, un-posing would keep a limb's shift as a
limb bent away from its straight rest bone.
"""

import numpy as np

from ...geometry.align import rotation_fit
from ...geometry.mesh import vertex_normals
from ...geometry.rotations import mat_to_aa, rodrigues
from .fit import fit_evaluator
from .tuning import LIMB_LOOSE_M, LIMB_MAX_DEG, LIMB_MIN_VERTS, LIMB_OWN_FRAC

# Limb segments re-posed against the silhouette-shaped surface, parents first: (rotated bone, bones whose vertices
# the segment owns). Their rotation is what explains a limb's shift in the photo; left to the surface step as
# vertex offsets, un-posing would keep it as a limb bent away from its bone in the rest mesh.
LIMB_SEGMENTS = tuple((f"{b}.{s}", (f"{b}.{s}", f"{b[:-1]}2.{s}") if b[-1] == "1" else (f"{b}.{s}",))
                      for s in ("L", "R")
                      for b in ("upperleg01", "lowerleg01", "foot", "upperarm01", "lowerarm01", "wrist"))


def refine_limbs(fit, model, surface_verts, max_deg=LIMB_MAX_DEG):
    """Re-pose the limbs so the body follows ``surface_verts`` (same topology, camera frame): per segment, parent
    first, the rotation about its joint (weighted Kabsch) that best carries the segment's body vertices onto the
    surface's, vertices that grew outwards (loose garments) down-weighted. Returns a new :class:`BodyFit` (the
    landmark numbers are the landmark fit's) and the corrections in degrees per segment."""
    from dataclasses import replace

    fm = fit_evaluator(model)
    names = list(model.joint_names)
    parents = np.asarray(model.parents)
    Wt = np.asarray(model.weights)
    target = np.asarray(surface_verts, dtype=np.float64)
    rotmats = np.array(fit.rotmats, dtype=np.float64)
    verts, joints, A = fm.posed(fit.shape, rotmats, fit.translation)
    faces = np.asarray(fit.faces)
    N = vertex_normals(verts, faces)
    growth = np.einsum("vc,vc->v", target - verts, N)
    loose = 1.0 / (1.0 + (np.maximum(growth, 0.0) / LIMB_LOOSE_M) ** 2)
    report = {}
    for bone, owners in LIMB_SEGMENTS:
        j = names.index(bone)
        cols = [names.index(o) for o in owners if o in names]
        w = Wt[:, cols].sum(axis=1) * loose
        sel = w > LIMB_OWN_FRAC * w.max() if w.max() > 0 else np.zeros(len(w), bool)
        if sel.sum() < LIMB_MIN_VERTS:
            continue
        h = joints[j]
        x, y, ww = verts[sel] - h, target[sel] - h, w[sel][:, None]
        Rd = rotation_fit(x, y, ww)
        ang = np.degrees(np.arccos(np.clip((np.trace(Rd) - 1) / 2, -1, 1)))
        if ang > max_deg:  # clamp: the same axis, at most max_deg
            Rd = rodrigues(mat_to_aa(Rd) * (max_deg / ang))
            ang = max_deg
        Gp = A[parents[j], :3, :3]           # parent's world rotation (skinning transforms share it)
        rotmats[j] = Gp.T @ Rd @ Gp @ rotmats[j]
        verts, joints, A = fm.posed(fit.shape, rotmats, fit.translation)
        report[bone] = float(ang)
    numbers = dict(fit.numbers, limb_refine_deg=report)
    return replace(fit, rotmats=rotmats, verts=verts, joints=joints, numbers=numbers), report

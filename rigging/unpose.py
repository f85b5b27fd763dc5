"""Un-posing a clothed mesh into the character's rest pose (A-pose by default, T-pose on request).

Conventions (``skinning.py``): local rotations are relative to the body model's zero pose and expressed in
the zero pose's axis-aligned frames. A rest pose is such a set of rotations (``rest_pose_rotations``); the
character's rest skeleton is the body posed that way, with axis-aligned joint frames again, so the photo
pose becomes rotations ``Q`` relative to the rest (``relative_rotations``): world(Q)·world(rest) = world(photo).

Un-posing a clothed vertex x (in the photo pose, body frame) with its skinning influences:
    rest = T_v(Q)⁻¹ · x − δ_v
where T_v(Q) = Σ_k w_k A_k(Q) is the vertex's blended transform of the *character's own* skinning from the
rest pose to the photo pose (what Blender's Armature modifier applies), and δ_v removes the body model's
pose-dependent offsets: for SMPL, δ = L_rest · (P(photo) − P(rest)) (the pose blend shapes of the photo
pose replaced by those of the rest pose, turned into rest-pose axes by the rest pose's blended rotation),
carried from body vertices to the clothed vertex by the weight transfer's closest-point correspondence.
``repose`` is the exact inverse: x = T_v(Q) · (rest + δ_v), except where blending made T_v(Q) nearly singular
(sharply bent joints): there the vertex is un-posed relative to its body point, with bounded magnification
(:func:`conditioned_inverse`).
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .body import skinning
from ..geometry.rotations import swing
from .weights import SkinWeights, transfer_weights

COND_FLOOR = 1.0 / 1.5       # smallest singular value the anchored inverse allows: offsets grow at most 1.5×
INVERSE_ROWS = 16384  # vertices un-posed per native call: ~0.1 s of SVD, a cancel check between [h26: 12 µs a vertex, loaded 2 cores]
COND_BLEND = (COND_FLOOR, 0.8)  # exact inverse above 0.8, anchored below 1/1.5, a smooth blend between

# (shoulder, elbow) joint names per arm: SMPL's, then MakeHuman/MPFB2's (Anny)
_ARM_WORDS = (
    {"left": ("left_shoulder", "left_elbow"), "right": ("right_shoulder", "right_elbow")},
    {"left": ("upperarm01.l", "lowerarm01.l"), "right": ("upperarm01.r", "lowerarm01.r")},
)


def arm_joints(model):
    """{'left': (shoulder, elbow), 'right': (…)} joint indices: ``model.arm_joints``, else known joint names
    (SMPL's, MakeHuman/MPFB2's)."""
    arms = getattr(model, "arm_joints", None)
    if arms:
        return arms
    names = [n.lower() for n in model.joint_names]
    for words in _ARM_WORDS:
        if all(s in names and e in names for s, e in words.values()):
            return {side: (names.index(s), names.index(e)) for side, (s, e) in words.items()}
    raise InputError(f"The body model '{model.name}' does not say where its arms are; "
                     "an A-pose or T-pose rest cannot be built (use rest_pose='zero').")


def rest_pose_rotations(model, shape=None, rest_pose="A", arm_angle_deg=45.0):
    """Local rotations (J×3×3, relative to the zero pose) of the rest pose.

    ``rest_pose``: 'A' (upper arms ``arm_angle_deg`` below horizontal in the frontal plane), 'T' (arms
    horizontal), 'zero' (the body model's own zero pose), or a (J, 3, 3) array used as it is.
    """
    J = model.n_joints
    if not isinstance(rest_pose, str):
        R = np.asarray(rest_pose, dtype=np.float64)
        if R.shape != (J, 3, 3):
            raise InputError(f"A rest pose needs {J} rotations, got shape {R.shape}.")
        return R.copy()
    kind = rest_pose.upper()
    R = np.tile(np.eye(3), (J, 1, 1))
    if kind == "ZERO":
        return R
    if kind not in ("A", "T"):
        raise InputError(f"Unknown rest pose '{rest_pose}': choose A-pose, T-pose or the model's zero pose.")
    _, joints = model.shaped(model.zero_shape() if shape is None else shape)
    drop = np.radians(arm_angle_deg if kind == "A" else 0.0)
    for shoulder, elbow in arm_joints(model).values():
        d = joints[elbow] - joints[shoulder]
        side = np.sign(d[0]) or 1.0
        target = np.array([side * np.cos(drop), -np.sin(drop), 0.0])
        # the shoulder's world rotation in the zero pose is the identity, so the local one equals it
        R[shoulder] = swing(d, target)
    return R


def world_rotations(rotmats, parents):
    W = np.array(rotmats, dtype=np.float64)
    for j in range(1, len(parents)):
        W[..., j, :, :] = W[..., parents[j], :, :] @ W[..., j, :, :]
    return W


def relative_rotations(rotmats, rest_rotmats, parents):
    """Rotations Q (…×J×3×3) relative to the rest pose: world(Q)_j · world(rest)_j = world(photo)_j."""
    Wq = world_rotations(rotmats, parents) @ np.swapaxes(world_rotations(rest_rotmats, parents), -1, -2)
    Q = Wq.copy()
    for j in range(1, len(parents)):
        Q[..., j, :, :] = np.swapaxes(Wq[..., parents[j], :, :], -1, -2) @ Wq[..., j, :, :]
    return Q


def character_transforms(rest_joints, parents, rotmats, translation=None):
    G, _ = skinning.forward_kinematics(rotmats, rest_joints, parents, translation)
    return skinning.skinning_transforms(G, rest_joints)


def repose(rest_verts, indices, weights, rest_joints, parents, rotmats, translation=None, offsets=None):
    """Pose the character: LBS of (rest + pose offsets) with local rotations relative to the rest pose."""
    A = character_transforms(rest_joints, parents, rotmats, translation)
    pts = rest_verts if offsets is None else rest_verts + offsets
    return skinning.lbs_sparse(pts, indices, weights, A)


@dataclass
class RigResult:
    rest_verts: np.ndarray        # (N, 3) clothed mesh in the rest pose
    rest_joints: np.ndarray       # (J, 3) joints in the rest pose
    rest_rotmats: np.ndarray      # (J, 3, 3) the rest pose relative to the body model's zero pose
    photo_pose: np.ndarray        # (J, 3, 3) photo pose relative to the rest pose
    photo_translation: np.ndarray  # (3,)
    skin: SkinWeights
    pose_offsets: np.ndarray      # (N, 3) δ: what was removed (repose(..., offsets=δ) gives the input back)
    ill_conditioned: int = 0      # vertices un-posed (partly) anchored to the body (see conditioned_inverse)


def unpose(model, shape, rotmats, translation, verts, faces, *, rest_pose="A", remove_pose_offsets=True,
           skin=None, weight_options=None, progress=None):
    """Rig and un-pose a clothed mesh that stands in the body's pose (``shape``, ``rotmats``, ``translation``).

    ``verts``/``faces``: the clothed mesh, body frame, aligned with ``model.forward(shape, rotmats, translation)``.
    ``skin``: precomputed ``SkinWeights`` (else ``transfer_weights`` with ``weight_options``).
    """
    report = progress or (lambda f, s: None)
    verts = np.asarray(verts, dtype=np.float64)
    rotmats = np.asarray(rotmats, dtype=np.float64)
    translation = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64)
    shape = model.zero_shape() if shape is None else shape
    posed = model.forward(shape, rotmats, translation)
    if skin is None:
        sub = (lambda f, s: report(0.8 * f, s)) if progress else None
        skin = transfer_weights(posed.verts, model.faces, model.weights, model.parents, verts, faces,
                                progress=sub, **(weight_options or {}))
    report(0.8, "Un-posing to the rest pose")
    R_rest = rest_pose_rotations(model, shape, rest_pose)
    rest_body = model.forward(shape, R_rest)
    Q = relative_rotations(rotmats, R_rest, model.parents)
    A = character_transforms(rest_body.joints, model.parents, Q, translation)
    T = skinning.blend_transforms_sparse(A, skin.indices, skin.weights.astype(np.float64))
    exact, anchored, alpha = conditioned_inverse(T, verts, skin.correspondence.point,
                                                 skin.correspondence.interpolate(model.faces, rest_body.verts))
    delta = np.zeros_like(exact)
    if remove_pose_offsets:
        P = model.pose_offsets(np.stack([rotmats, R_rest]))
        if np.ndim(P):
            L_rest = skinning.blend_transforms(rest_body.transforms, model.weights)[:, :, :3]
            body_delta = np.einsum("vab,vb->va", L_rest, P[0] - P[1])
            delta = skin.correspondence.interpolate(model.faces, body_delta)
            exact = exact - delta
    # the anchored rest positions start from the body's own rest surface, whose pose offsets are already the rest
    # pose's: only the exact inverse needs δ removed
    rest = exact + alpha[:, None] * (anchored - exact)
    report(1.0, "Un-posed")
    return RigResult(rest, rest_body.joints, R_rest, Q, translation, skin, delta,
                     ill_conditioned=int((alpha > 0).sum()))


def conditioned_inverse(T, verts, body_points, body_rest_points):
    """Un-pose ``verts`` through their blended transforms ``T`` (N×3×4), safely where blending made T nearly
    singular.

    Blending rotations that differ a lot (a knee or elbow bent past ~120°, a joint turned half round) shrinks the
    blended 3×3 part: its smallest singular value s falls towards 0, so the exact inverse magnifies any offset from
    the body by 1/s (2.8× at a 137° elbow; a 180° joint is singular). Where s < ``COND_BLEND[1]`` the vertex is also
    un-posed *anchored* to its body point b (posed) and b_rest (the same surface point in the rest pose):
    ``b_rest + T_f⁻¹ (x − b)`` with T_f's singular values floored at ``COND_FLOOR``, so no offset grows more than
    1/``COND_FLOOR`` = 1.5×. The two blend smoothly (alpha: 0 where s ≥ COND_BLEND[1], 1 where s ≤ COND_BLEND[0]).

    Returns (exact N×3, anchored N×3, alpha N)."""
    n = len(T)
    exact, anchored, alpha = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
    # some rows at a time: one SVD of every vertex's matrix was a single native call of ~1 s on a learned mesh
    # (150 k vertices), and a job's cancel check waits for it; the rows are independent
    for a in range(0, n, INVERSE_ROWS):
        b = min(n, a + INVERSE_ROWS)
        exact[a:b], anchored[a:b], alpha[a:b] = _conditioned_rows(T[a:b], verts[a:b], body_points[a:b],
                                                                  body_rest_points[a:b])
    return exact, anchored, alpha


def _conditioned_rows(T, verts, body_points, body_rest_points):
    """``conditioned_inverse`` of some rows."""
    M = T[:, :, :3]
    U, S, Vt = np.linalg.svd(M)
    s_min = S[:, -1]
    lo, hi = COND_BLEND
    alpha = np.clip((hi - s_min) / (hi - lo), 0.0, 1.0)
    alpha = alpha * alpha * (3 - 2 * alpha)
    # exact inverse through the SVD (never raises on a singular matrix; those vertices are fully anchored)
    inv_exact = np.einsum("nji,nj,nkj->nik", Vt, 1.0 / np.maximum(S, 1e-12), U)
    exact = np.einsum("nij,nj->ni", inv_exact, verts - T[:, :, 3])
    exact = np.where((alpha < 1.0)[:, None], exact, 0.0)
    anchored = exact.copy()
    sel = np.nonzero(alpha > 0)[0]
    if len(sel):
        inv_f = np.einsum("nji,nj,nkj->nik", Vt[sel], 1.0 / np.maximum(S[sel], COND_FLOOR), U[sel])
        anchored[sel] = body_rest_points[sel] + np.einsum("nij,nj->ni", inv_f, verts[sel] - body_points[sel])
    return exact, anchored, alpha

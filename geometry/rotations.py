"""Rotations, in one place: matrix ↔ axis-angle ↔ quaternion, the smallest rotation between two directions,
frames from two directions, and quaternion interpolation.

scipy's ``Rotation`` does the conversions; this module adds what scipy lacks (the smallest rotation between
directions, frames from two axes, sign-continuous quaternion tracks, pairwise slerp) and keeps the
project's conventions: matrices act on column vectors, quaternions are (w, x, y, z) like Blender's, every
function is vectorised over leading axes.
"""

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["rodrigues", "mat_to_aa", "mat_to_quat", "quat_to_mat", "swing", "frame_from", "align_two",
           "continuous_quats", "slerp", "angle_between"]


def _flat(R):
    R = np.asarray(R, dtype=np.float64)
    return R.reshape(-1, 3, 3), R.shape[:-2]


def rodrigues(axis_angle):
    """Rotation matrices (…×3×3) from axis-angle vectors (…×3)."""
    aa = np.asarray(axis_angle, dtype=np.float64)
    lead = aa.shape[:-1]
    if aa.size == 0:
        return np.zeros(lead + (3, 3))
    return Rotation.from_rotvec(aa.reshape(-1, 3)).as_matrix().reshape(lead + (3, 3))


def mat_to_aa(R):
    """Axis-angle vectors (…×3) of rotation matrices (…×3×3); exact at and near a half turn."""
    flat, lead = _flat(R)
    if flat.size == 0:
        return np.zeros(lead + (3,))
    return Rotation.from_matrix(flat).as_rotvec().reshape(lead + (3,))


def mat_to_quat(R):
    """Unit quaternions (…×4, w x y z) of rotation matrices (…×3×3)."""
    flat, lead = _flat(R)
    if flat.size == 0:
        return np.zeros(lead + (4,))
    q = Rotation.from_matrix(flat).as_quat()  # x y z w
    return np.concatenate([q[:, 3:], q[:, :3]], axis=1).reshape(lead + (4,))


def quat_to_mat(q):
    """Rotation matrices (…×3×3) of quaternions (…×4, w x y z; normalised here)."""
    q = np.asarray(q, dtype=np.float64)
    lead = q.shape[:-1]
    if q.size == 0:
        return np.zeros(lead + (3, 3))
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(np.concatenate([flat[:, 1:], flat[:, :1]], axis=1)).as_matrix().reshape(lead + (3, 3))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n < 1e-12, 1.0, n), n[..., 0]


def swing(a, b):
    """Smallest rotations (…×3×3) taking directions a onto directions b (any length; identity where either is
    degenerate; a half turn about an axis perpendicular to a where they are opposite)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    u, nu = _unit(a)
    v, nv = _unit(b)
    bad = (nu < 1e-9) | (nv < 1e-9) | ~np.isfinite(nu * nv)
    w = np.cross(u, v)
    c = np.sum(u * v, axis=-1)
    anti = (c < -1.0 + 1e-9) & ~bad
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    R = np.eye(3) + K + (K @ K) / np.where(anti, 1.0, 1.0 + c)[..., None, None]
    if np.any(anti):
        alt = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
        perp, _ = _unit(np.cross(u, alt))
        R180 = 2 * perp[..., :, None] * perp[..., None, :] - np.eye(3)
        R = np.where(anti[..., None, None], R180, R)
    if np.any(bad):
        R = np.where(bad[..., None, None], np.eye(3), R)
    return R


def frame_from(x_axis, y_axis):
    """Right-handed orthonormal frame (columns x, y, z) with y exactly along y_axis and x as close as possible
    to x_axis (identity when the axes are degenerate)."""
    x_axis = np.asarray(x_axis, dtype=np.float64)
    ny = np.linalg.norm(y_axis)
    if ny < 1e-9 or not np.isfinite(ny):
        return np.eye(3)
    y = np.asarray(y_axis, dtype=np.float64) / ny
    x = x_axis - np.dot(x_axis, y) * y
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        return np.eye(3)
    x = x / nx
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _frame_first(a, b):
    """Frame (columns) whose first axis is along a, second in the a-b plane."""
    e1, _ = _unit(np.asarray(a, dtype=np.float64))
    b = np.asarray(b, dtype=np.float64)
    e2, _ = _unit(b - np.sum(b * e1, axis=-1, keepdims=True) * e1)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def align_two(a_from, b_from, a_to, b_to):
    """Rotation taking a_from exactly onto a_to and b_from as close as possible to b_to."""
    return _frame_first(a_to, b_to) @ np.swapaxes(_frame_first(a_from, b_from), -1, -2)


def continuous_quats(q):
    """Quaternions (frames × … × 4) with signs flipped along axis 0 so consecutive ones share a hemisphere."""
    q = np.array(q, dtype=np.float64)
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return q


def slerp(q0, q1, t):
    """Spherical interpolation between unit quaternions q0, q1 (…×4) with weights t (…), pairwise and vectorised
    (scipy's Slerp interpolates one track, not many pairs at once); the shorter arc is taken."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where((d < 0)[..., None], -q1, q1)
    theta = np.arccos(np.clip(np.abs(d), -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6
    s0 = np.where(near, 1 - t, np.sin((1 - t) * theta) / np.where(near, 1.0, sin))
    s1 = np.where(near, t, np.sin(t * theta) / np.where(near, 1.0, sin))
    return _unit(s0[..., None] * q0 + s1[..., None] * q1)[0]


def angle_between(R1, R2):
    """Angle (radians, …) of the relative rotation R1ᵀ R2."""
    rel = np.swapaxes(np.asarray(R1, dtype=np.float64), -1, -2) @ np.asarray(R2, dtype=np.float64)
    c = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))

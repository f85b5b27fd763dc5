"""Forward kinematics and linear blend skinning in numpy (batched over poses where it helps).

Conventions used across the rigging core:
- joints are ordered so that every parent comes before its children; ``parents[0] == -1``;
- ``rotmats`` are local joint rotations (…×J×3×3) relative to the rest pose, about the joint's position;
- a world transform ``G[j]`` maps joint j's rest-aligned local frame to the world; the skinning
  transform ``A[j] = G[j] · translate(-rest_joint[j])`` maps a rest-pose point to its posed position.
"""

import numpy as np


def check_parents(parents):
    parents = np.asarray(parents, dtype=np.int64)
    if parents[0] != -1 or np.any(parents[1:] >= np.arange(1, len(parents))) or np.any(parents[1:] < 0):
        raise ValueError("joints must be ordered parents-first with a single root at index 0")
    return parents


def forward_kinematics(rotmats, rest_joints, parents, root_translation=None):
    """World transforms (…×J×4×4) and posed joint positions (…×J×3).

    ``rotmats``: …×J×3×3 local rotations; ``rest_joints``: …×J×3 or J×3; ``root_translation``: …×3.
    The loop runs over joints (tens), never over vertices.
    """
    rotmats = np.asarray(rotmats, dtype=np.float64)
    batch = rotmats.shape[:-3]
    J = rotmats.shape[-3]
    rest = np.broadcast_to(np.asarray(rest_joints, dtype=np.float64), batch + (J, 3))
    G = np.zeros(batch + (J, 4, 4))
    G[..., 3, 3] = 1.0
    for j in range(J):
        p = parents[j]
        if p < 0:
            G[..., j, :3, :3] = rotmats[..., j, :, :]
            G[..., j, :3, 3] = rest[..., j, :]
            if root_translation is not None:
                G[..., j, :3, 3] += np.asarray(root_translation, dtype=np.float64)
        else:
            local_t = rest[..., j, :] - rest[..., p, :]
            G[..., j, :3, :3] = G[..., p, :3, :3] @ rotmats[..., j, :, :]
            G[..., j, :3, 3] = (G[..., p, :3, :3] @ local_t[..., None])[..., 0] + G[..., p, :3, 3]
    return G, G[..., :3, 3].copy()


def skinning_transforms(G, rest_joints):
    """A = G · translate(-rest_joint): maps rest-pose points to posed points, per joint (…×J×4×4)."""
    A = G.copy()
    A[..., :3, 3] -= np.einsum("...ij,...j->...i", G[..., :3, :3], np.broadcast_to(rest_joints, G.shape[:-2] + (3,)))
    return A


def blend_transforms(A, weights):
    """Per-vertex blended 3×4 transforms (…×V×3×4) from dense ``weights`` (V×J)."""
    return np.einsum("vj,...jab->...vab", weights, A[..., :3, :])


def blend_transforms_sparse(A, indices, weights):
    """Per-vertex blended 3×4 transforms (…×V×3×4) from sparse influences (V×K indices and weights)."""
    return np.einsum("vk,...vkab->...vab", weights, A[..., indices, :3, :])


def apply_blended(T, points):
    """Apply per-vertex 3×4 transforms T (…×V×3×4) to points (…×V×3)."""
    return np.einsum("...vab,...vb->...va", T[..., :3], points) + T[..., 3]


def lbs(rest_verts, weights, A):
    """Linear blend skinning with dense weights: posed vertices (…×V×3)."""
    return apply_blended(blend_transforms(A, weights), rest_verts)


def lbs_sparse(rest_verts, indices, weights, A):
    """Linear blend skinning with at most K influences per vertex: posed vertices (…×V×3)."""
    return apply_blended(blend_transforms_sparse(A, indices, weights), rest_verts)



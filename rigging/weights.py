"""Skinning-weight transfer from a posed body to a clothed mesh in the same pose.

Steps (all vectorised; loops run over joints or smoothing iterations, never over vertices):
1. Correspondence: for every clothed vertex, the closest point on the body surface (exact point–triangle
   distance over the faces owning the k nearest surface samples, from a cKDTree), as a face index and
   barycentric coordinates. The same correspondence carries any other per-body-vertex quantity (e.g.
   SMPL's pose-dependent offsets, see ``unpose.py``).
2. Weights = barycentric blend of that face's three vertex weight rows.
3. Smoothing over the clothed mesh's own connectivity: ``iterations`` steps of w ← (1−λ)w + λ·mean(neighbours)
   with a sparse adjacency matrix.
4. The far rule (loose skirts, long hair, capes): a vertex far from the body must not be torn between
   branches of the skeleton (both legs, say). Its weights are collapsed onto one chain of the joint tree
   (``chain_weights``): walking down from the root, at each joint whose child subtrees hold masses
   m1 ≥ m2 ≥ …, the dominant subtree keeps (m1 − m2)/m1 of its weight and the rest moves onto that joint.
   So a skirt hem between the legs (left and right hip about equal) collapses onto the pelvis, a hem at
   the side weighted to one thigh stays on that leg's chain (thigh + pelvis, never the other leg), hair
   keeps head + neck, and the result varies continuously along the hem. The far weights blend in with
   distance: factor f = smoothstep((dist − near) / (far − near)), weights = (1−f)·near + f·chain, so
   vertices within ``near`` of the body are untouched and those beyond ``far`` lie on a single chain.
5. Pruning to at most ``max_influences`` (4) largest weights, renormalised to sum 1.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from ..geometry.mesh import neighbour_mean_operator
from ..geometry.proximity import Correspondence, closest_points


def _noop(fraction, stage):
    pass


def smooth(values, operator, iterations=10, strength=0.5, sparse_above=32, drop=1e-5):
    """``iterations`` explicit Laplacian steps: x ← (1−λ)x + λ·M x.

    With many columns (a rig of a hundred bones, each vertex touched by a handful) the values are kept as
    a sparse matrix, entries below ``drop`` discarded after each step (then the rows are renormalised to
    their former sums), which is several times faster than dense columns.
    """
    if values.shape[1] <= sparse_above:
        x = values
        for _ in range(iterations):
            x = (1 - strength) * x + strength * (operator @ x)
        return x
    sums = values.sum(axis=1)
    x = scipy.sparse.csr_matrix(values)
    op = scipy.sparse.csr_matrix(operator)
    for _ in range(iterations):
        x = (1 - strength) * x + strength * (op @ x)
        x.data[x.data < drop] = 0
        x.eliminate_zeros()
    out = x.toarray()
    scale = sums / np.maximum(out.sum(axis=1), 1e-30)
    return (out * scale[:, None]).astype(values.dtype)


def tree_tables(parents):
    """(ancestor-or-self matrix J×J bool: anc[a, j] = a is j or an ancestor of j; depth (J,); LCA table J×J)."""
    parents = np.asarray(parents)
    J = len(parents)
    anc = np.eye(J, dtype=bool)
    depth = np.zeros(J, dtype=np.int64)
    for j in range(1, J):
        anc[:, j] |= anc[:, parents[j]]
        depth[j] = depth[parents[j]] + 1
    common = anc[:, :, None] & anc[:, None, :]            # a is an ancestor of both j and k
    lca = np.argmax(np.where(common, depth[:, None, None] + 1, 0), axis=0)  # deepest common ancestor
    return anc, depth, lca


def chain_weights(dense, parents, tables=None):
    """Collapse every row of ``dense`` (N×J) onto one chain from the root (see the module docstring).

    Walking down from the root, at each joint c with weighted child subtrees of masses m1 ≥ m2 ≥ …:
    the dominant child's subtree keeps (m1 − m2)/m1 of its weights, everything else below c (the other
    subtrees and the removed part) moves onto c, and the walk continues into the dominant child. The
    result is continuous in the weights (at m1 = m2 both branches collapse fully onto c) and lies on a
    single root→leaf chain. Returns (weights N×J, last joint of each chain).
    """
    anc, depth, _ = tree_tables(parents) if tables is None else tables
    parents = np.asarray(parents)
    W = np.array(dense, dtype=np.float64)
    N, J = W.shape
    rows = np.arange(N)
    c = np.zeros(N, dtype=np.int64)
    ancT = anc.T.astype(np.float64)
    for _ in range(int(depth.max()) + 1):
        S = W @ ancT                                      # subtree masses
        m = np.where(parents[None, :] == c[:, None], S, -1.0)
        if J > 1:
            top2 = np.argpartition(-m, 1, axis=1)[:, :2]
            m_top = np.take_along_axis(m, top2, axis=1)
            swap = m_top[:, 1] > m_top[:, 0]
            k1 = np.where(swap, top2[:, 1], top2[:, 0])
            m1 = np.maximum(m_top.max(axis=1), 0)
            m2 = np.clip(m_top.min(axis=1), 0, None)
        else:
            break
        go = m1 > 1e-12
        if not go.any():
            break
        below = anc[c] & (np.arange(J)[None, :] != c[:, None])  # strictly inside c's subtree
        in_k1 = anc[k1]
        s = np.where(go, (m1 - m2) / np.where(go, m1, 1), 1.0)
        keep = np.where(in_k1, s[:, None], np.where(below, 0.0, 1.0))
        keep[~go] = 1.0
        moved = (W * (1 - keep)).sum(axis=1)
        W *= keep
        W[rows, c] += moved
        c = np.where(go, k1, c)
    return W.astype(dense.dtype), c


def prune(dense, max_influences=4):
    """Top ``max_influences`` weights per row, renormalised: (indices N×K int32, weights N×K float32)."""
    N, J = dense.shape
    K = min(max_influences, J)
    idx = np.argpartition(-dense, K - 1, axis=1)[:, :K] if J > K else np.tile(np.arange(J), (N, 1))
    w = np.take_along_axis(dense, idx, axis=1)
    order = np.argsort(-w, axis=1)
    idx, w = np.take_along_axis(idx, order, axis=1), np.take_along_axis(w, order, axis=1)
    w = np.clip(w, 0, None)
    s = w.sum(axis=1, keepdims=True)
    empty = s[:, 0] <= 0
    w[empty] = 0
    w[empty, 0] = 1
    s[empty] = 1
    w = w / s
    if K < max_influences:  # pad unused slots (index 0, weight 0)
        idx = np.pad(idx, ((0, 0), (0, max_influences - K)))
        w = np.pad(w, ((0, 0), (0, max_influences - K)))
    w = w.astype(np.float32)
    w[:, 0] += 1 - w.sum(axis=1)  # exact float32 sums
    return idx.astype(np.int32), w


def to_dense(indices, weights, n_joints):
    out = np.zeros((len(indices), n_joints))
    np.add.at(out, (np.arange(len(indices))[:, None], indices), weights)
    return out


@dataclass
class SkinWeights:
    indices: np.ndarray        # (N, 4) int32
    weights: np.ndarray        # (N, 4) float32, rows sum to 1
    correspondence: Correspondence
    far_factor: np.ndarray     # (N,) 0 = near the body (plain transfer) … 1 = far (single chain)


def transfer_weights(body_verts, body_faces, body_weights, parents, verts, faces, *, max_influences=4,
                     iterations=10, strength=0.5, near=0.03, far=0.08, k=8, progress=None, correspondence=None):
    """Skinning weights for the clothed mesh (``verts``, ``faces``) from the posed body in the same pose.

    ``body_weights``: dense (Vb×J) rows summing to 1; ``parents``: the joint tree (parents first).
    Distances ``near``/``far`` are in metres (the far rule of the module docstring). ``correspondence``: a known
    one (e.g. :func:`vertex_correspondence`) instead of the closest-point search.
    """
    progress = progress or _noop
    body_weights = np.asarray(body_weights)
    J = body_weights.shape[1]
    progress(0.0, "Matching the clothed surface to the body")
    corr = correspondence if correspondence is not None else closest_points(body_verts, body_faces, verts, k=k)
    progress(0.4, "Transferring skinning weights")
    # smooth only the joints that carry weight, plus their ancestors (where the far rule may move weight)
    tables = tree_tables(parents)
    active = np.flatnonzero(tables[0][:, body_weights.max(axis=0) > 0].any(axis=1))
    w = corr.interpolate(body_faces, body_weights[:, active].astype(np.float32))
    if iterations and faces is not None and len(faces):
        w = smooth(w, neighbour_mean_operator(faces, len(verts)), iterations, strength)
    progress(0.7, "Keeping loose parts on one bone chain")
    t = np.clip((corr.distance - near) / max(far - near, 1e-9), 0, 1)
    f = t * t * (3 - 2 * t)
    sel = np.flatnonzero(f > 0)
    if len(sel):
        dense = np.zeros((len(sel), J), dtype=np.float32)
        dense[:, active] = w[sel]
        chained, _ = chain_weights(dense, parents, tables)
        w[sel] = (1 - f[sel, None]) * w[sel] + f[sel, None] * chained[:, active]
    progress(0.9, "Pruning to four influences")
    idx, wt = prune(w, max_influences)
    progress(1.0, "Skinning weights done")
    return SkinWeights(active[idx].astype(np.int32), wt, corr, f)


def concat_skins(*skins):
    """One SkinWeights for meshes stacked in this order (the vertices of each after those of the ones before)."""
    cat = np.concatenate
    corr = Correspondence(cat([k.correspondence.face for k in skins]), cat([k.correspondence.bary for k in skins]),
                          cat([k.correspondence.point for k in skins]),
                          cat([k.correspondence.distance for k in skins]))
    return SkinWeights(cat([k.indices for k in skins]).astype(np.int32), cat([k.weights for k in skins]), corr,
                       cat([np.asarray(k.far_factor, dtype=np.float64) for k in skins]))

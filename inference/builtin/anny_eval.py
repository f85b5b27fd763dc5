"""A fast evaluator of the Anny body for the fit: a batch of poses and shapes at once, only the model points the
fit needs (keypoint regressor rows pushed through skinning, ``kp_k = Σ_j A_j P_kj`` with P linear in the blend-shape
coefficients), and the posed mesh for one shape when asked. Batched forward kinematics by tree level.
"""

from functools import lru_cache

import numpy as np

from ...rigging.body import skinning
from .tuning import PAIR_MIN_WEIGHT


class FastAnny:
    """What the optimiser needs from Anny, precomputed once: tree levels, keypoint P matrices, blend shapes.

    ``landmark_map``: {landmark id: ("kp", keypoint label) or ("joint", bone name)}, the model points to evaluate.
    Built on ``AnnyModel.sparse_blendshapes()``, to pose only what each step needs; ``tests/pure/test_builtin_fit.py``
    checks the result against ``AnnyModel.forward``."""

    def __init__(self, model, landmark_map):
        self.model = model
        bs = model.sparse_blendshapes()
        self._bs = bs
        names = list(model.joint_names)
        self.names = names
        parents = np.asarray(model.parents)
        self.parents = parents
        J = len(parents)
        depth = np.zeros(J, np.int64)
        for j in range(1, J):
            depth[j] = depth[parents[j]] + 1
        self.levels = [np.nonzero(depth == d)[0] for d in range(1, depth.max() + 1)]
        # keypoints
        kp_labels = list(model.keypoint_labels)
        self.landmarks = sorted(landmark_map)
        kp_rows, joint_ids, self.lm_kind = [], [], []
        for i in self.landmarks:
            kind, name = landmark_map[i]
            self.lm_kind.append(kind)
            kp_rows.append(kp_labels.index(name) if kind == "kp" else -1)
            joint_ids.append(names.index(name) if kind == "joint" else -1)
        self.kp_rows = np.array(kp_rows)
        self.joint_ids = np.array(joint_ids)
        self.is_kp = self.kp_rows >= 0
        reg = model.keypoint_regressor[self.kp_rows[self.is_kp]]   # Kk×V
        W = model.weights                                          # V×J
        import scipy.sparse as sp
        R = sp.csr_matrix(reg)
        # pairs (k, j) with Σ_v r_kv w_vj ≠ 0
        RW = (R @ sp.csr_matrix(W)).tocoo()
        keep = np.abs(RW.data) > PAIR_MIN_WEIGHT
        self.pair_k = RW.row[keep]
        self.pair_j = RW.col[keep]
        self.pair_w = RW.data[keep]
        npair = len(self.pair_k)
        # M: rows = pairs, cols = vertices, value r_kv w_vj
        rr = R.tocoo()
        rows_k, cols_v, vals_r = rr.row, rr.col, rr.data
        # vectorised construction: for each (k, v) entry and each j with w_vj > 0
        Wc = sp.csr_matrix(W)
        nnz_per_v = np.diff(Wc.indptr)
        rep = nnz_per_v[cols_v]
        ent_k = np.repeat(rows_k, rep)
        ent_v = np.repeat(cols_v, rep)
        ent_r = np.repeat(vals_r, rep)
        start = Wc.indptr[cols_v]
        off = np.arange(rep.sum()) - np.repeat(np.cumsum(rep) - rep, rep)
        idx = np.repeat(start, rep) + off
        ent_j = Wc.indices[idx]
        ent_w = Wc.data[idx]
        key = ent_k * J + ent_j
        pair_key = self.pair_k * J + self.pair_j
        order = np.argsort(pair_key)
        pos = np.searchsorted(pair_key[order], key)
        pos = np.clip(pos, 0, npair - 1)
        valid = pair_key[order][pos] == key
        prow = order[pos[valid]]
        M = sp.csr_matrix((ent_r[valid] * ent_w[valid], (prow, ent_v[valid])), shape=(npair, W.shape[0]))
        self.P_template = M @ model.template                      # npair×3
        # blend shapes: sparse V×K per axis (newborn shapes are skipped: the fit keeps adults)
        bs_v, bs_s, delta = bs.vertex, bs.shape, bs.delta
        Kbs = len(model.blendshape_labels)
        self.P_bs = np.zeros((Kbs, npair, 3))
        for a in range(3):   # transient sparse V×K matrices: only their product with M is kept
            B = sp.csr_matrix((delta[:, a], (bs_v, bs_s)), shape=(W.shape[0], Kbs))
            self.P_bs[:, :, a] = (M @ B).toarray().T
            del B
        # the blend-shape entries are grouped by shape: ptr[k]:ptr[k+1] are shape k's (for rest_verts)
        self.bs_ptr = np.searchsorted(bs_s, np.arange(Kbs + 1))
        self.newborn = np.asarray(bs.newborn, bool)
        self.W = sp.csr_matrix(W)
        self.K = int(self.is_kp.sum())
        self.S = sp.csr_matrix((np.ones(npair), (self.pair_k, np.arange(npair))), shape=(self.K, npair))

    def rest_verts(self, coeff):
        """Rest vertices (V×3) for one coefficient vector (adult shapes: no newborn blend shapes)."""
        if np.any(coeff[self.newborn] != 0):
            return self.model.shaped_from_coeff(coeff) if hasattr(self.model, "shaped_from_coeff") else None
        bs = self._bs
        cols = np.nonzero(coeff)[0]
        start, count = self.bs_ptr[cols], np.diff(self.bs_ptr)[cols]
        idx = np.repeat(start - np.concatenate([[0], np.cumsum(count)[:-1]]), count) + np.arange(count.sum())
        w = coeff[bs.shape[idx]]
        v = bs.vertex[idx]
        V = len(self.model.template)
        off = np.stack([np.bincount(v, weights=w * bs.delta[idx, a], minlength=V) for a in range(3)], axis=1)
        return self.model.template + off

    def posed(self, shape, rotmats, trans):
        """(posed verts V×3, posed joints J×3, skinning transforms J×4×4) for one shape and pose."""
        shape = np.asarray(shape, dtype=np.float64)
        coeff = self.model.blendshape_coefficients(shape[None])[0]
        verts = self.rest_verts(coeff)
        if verts is None:  # a newborn shape: use the model's own (slower) path
            p = self.model.forward(shape, rotmats, trans)
            return p.verts, p.joints, p.transforms
        heads = self._bs.head_template + np.einsum("k,kjc->jc", coeff, self._bs.head_blendshapes)
        G = self.fk(np.asarray(rotmats)[None], heads[None], np.asarray(trans)[None])[0]
        A = skinning.skinning_transforms(G, heads)
        T = (self.W @ A[:, :3, :].reshape(len(heads), 12)).reshape(-1, 3, 4)
        return skinning.apply_blended(T, verts), G[:, :3, 3].copy(), A

    def rest(self, coeff):
        """Batched rest heads (B×J×3) and keypoint P (B×npair×3) for coefficient rows (B×K)."""
        cols = np.nonzero(np.any(coeff != 0, axis=0))[0]
        c = coeff[:, cols]
        heads = self._bs.head_template + np.einsum("bk,kjc->bjc", c, self._bs.head_blendshapes[cols])
        P = self.P_template + np.einsum("bk,kpc->bpc", c, self.P_bs[cols])
        return heads, P

    def fk(self, R, heads, trans):
        """Batched FK by tree level: world transforms G (B×J×4×4) for local rotations R (B×J×3×3)."""
        Bn, J = R.shape[:2]
        G = np.zeros((Bn, J, 4, 4))
        G[:, :, 3, 3] = 1
        G[:, 0, :3, :3] = R[:, 0]
        G[:, 0, :3, 3] = heads[:, 0] + trans
        for lvl in self.levels:
            p = self.parents[lvl]
            Gp = G[:, p]
            loc = heads[:, lvl] - heads[:, p]
            T = np.zeros(Gp.shape)
            T[..., 3, 3] = 1
            T[..., :3, :3] = Gp[..., :3, :3] @ R[:, lvl]
            T[..., :3, 3] = np.einsum("bjac,bjc->bja", Gp[..., :3, :3], loc) + Gp[..., :3, 3]
            G[:, lvl] = T
        return G

    def points(self, G, heads, P):
        """Model points (B×L×3) for the mapped landmarks."""
        Rg = G[..., :3, :3]
        tg = G[..., :3, 3] - np.einsum("bjac,bjc->bja", Rg, heads)     # skinning translation
        Rp = Rg[:, self.pair_j]
        contrib = np.einsum("bpac,bpc->bpa", Rp, P) + tg[:, self.pair_j] * self.pair_w[None, :, None]
        Bn, npair = contrib.shape[:2]
        kp = (self.S @ contrib.transpose(1, 0, 2).reshape(npair, -1)).reshape(self.K, Bn, 3).transpose(1, 0, 2)
        out = np.zeros((G.shape[0], len(self.landmarks), 3))
        out[:, self.is_kp] = kp
        out[:, ~self.is_kp] = G[:, self.joint_ids[~self.is_kp]][..., :3, 3]
        return out


@lru_cache(maxsize=4)
def fast_anny(model, landmark_map_items):
    """The cached evaluator for ``model`` and a landmark map given as a tuple of its items (hashable)."""
    return FastAnny(model, dict(landmark_map_items))

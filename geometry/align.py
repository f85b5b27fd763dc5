"""Rigid and similarity fits between point sets (weighted Kabsch / Umeyama 1991), one SVD for all of them."""

from dataclasses import dataclass

import numpy as np


@dataclass
class Similarity:
    """x ↦ scale · R x + t."""

    scale: float
    R: np.ndarray
    t: np.ndarray

    def apply(self, x):
        return self.scale * np.asarray(x, np.float64) @ self.R.T + self.t

    def inverse(self, y):
        return ((np.asarray(y, np.float64) - self.t) @ self.R) / self.scale


def _procrustes(M):
    """Nearest rotations (…×3×3) to ``M`` in the Frobenius norm, and trace(S·D) of the SVD (the similarity's
    scale numerator). A reflection is turned into the nearest rotation by flipping the weakest axis."""
    U, S, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt, S[..., 0] + S[..., 1] + d * S[..., 2]


def nearest_rotation(M):
    """Nearest rotations (…×3×3) to the matrices ``M`` in the Frobenius norm."""
    return _procrustes(M)[0]


def rotation_fit(src, dst, weights=None):
    """The rotation R (3×3) about the origin that best takes ``src`` (N, 3) onto ``dst`` (N, 3), least squares with
    optional per-point ``weights`` (weighted Kabsch)."""
    w = np.ones((len(src), 1)) if weights is None else np.asarray(weights, np.float64).reshape(-1, 1)
    return nearest_rotation((np.asarray(dst, np.float64) * w).T @ np.asarray(src, np.float64))


def similarity_fit(src, dst, weights=None):
    """Least-squares similarity taking ``src`` (N, 3) onto ``dst`` (N, 3) (Umeyama 1991), optional weights."""
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    a, b = src - mu_s, dst - mu_d
    R, trace = _procrustes((b * w[:, None]).T @ a)
    var = w @ (a * a).sum(1)
    scale = float(trace / max(var, 1e-18))
    return Similarity(scale, R, mu_d - scale * R @ mu_s)

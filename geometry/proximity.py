"""Closest points on a triangle mesh: exact point–triangle distances over the faces owning the k nearest surface
samples (a cKDTree), as face indices and barycentric coordinates, and the trivial correspondence of a mesh that is
the body displaced. Shared by weight transfer, decimation and the texel fill."""

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class Correspondence:
    face: np.ndarray      # (N,) body face index of each query's closest point
    bary: np.ndarray      # (N, 3) barycentric coordinates within that face
    point: np.ndarray     # (N, 3) the closest point
    distance: np.ndarray  # (N,) distance from the query to it

    def interpolate(self, body_faces, values):
        """Blend per-body-vertex ``values`` (Vb×…) at the closest points: (N×…)."""
        corners = np.asarray(values)[np.asarray(body_faces)[self.face]]  # N×3×…
        return np.einsum("nk,nk...->n...", self.bary, corners)


def _dot(x, y):
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def closest_points_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p (all …×3): (point, barycentrics …×3).

    Voronoi-region tests after Ericson, "Real-Time Collision Detection" §5.1.5, vectorised with masks.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    bad = ~np.isfinite(v) | ~np.isfinite(w)  # degenerate triangle: fall back to the edge tests below
    v[bad], w[bad] = 1 / 3, 1 / 3
    # later assignments win: apply the region tests in reverse priority
    zero, one = np.zeros_like(v), np.ones_like(v)
    for mask, vv, ww in (
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 1 - t_bc, t_bc),  # edge BC
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), zero, t_ac),                # edge AC
        ((d6 >= 0) & (d5 <= d6), zero, one),                             # vertex C
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), t_ab, zero),                 # edge AB
        ((d3 >= 0) & (d4 <= d3), one, zero),                             # vertex B
        ((d1 <= 0) & (d2 <= 0), zero, zero),                             # vertex A
    ):
        v = np.where(mask, vv, v)
        w = np.where(mask, ww, w)
    v = np.nan_to_num(v)
    w = np.nan_to_num(w)
    point = a + v[..., None] * ab + w[..., None] * ac
    return point, np.stack([1 - v - w, v, w], axis=-1)


def _face_samples(tri, spacing):
    """Points covering every triangle at about ``spacing``: centroids of an m×m split of each face.

    Returns (samples S×3, owning face S, bound S) where every point of the face lies within ``bound`` of
    one of its samples (bound = longest edge / m).
    """
    edges = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]], axis=1)
    longest = np.linalg.norm(edges, axis=-1).max(axis=1)
    m = np.clip(np.ceil(longest / spacing), 1, 32).astype(np.int64)
    pts, owner, bound = [], [], []
    for mm in np.unique(m):
        faces = np.flatnonzero(m == mm)
        # barycentric centroids of the mm² sub-triangles (upward and downward ones)
        i, j = np.meshgrid(np.arange(mm), np.arange(mm), indexing="ij")
        up = (i + j) <= mm - 1
        b_up = np.stack([i[up] + 1 / 3, j[up] + 1 / 3], -1)
        down = (i + j) <= mm - 2
        b_dn = np.stack([i[down] + 2 / 3, j[down] + 2 / 3], -1)
        b = np.concatenate([b_up, b_dn]) / mm
        bary = np.concatenate([1 - b.sum(axis=1, keepdims=True), b], axis=1)  # n×3
        t = tri[faces]
        pts.append(np.einsum("nk,fkc->fnc", bary, t).reshape(-1, 3))
        owner.append(np.repeat(faces, len(bary)))
        bound.append(np.repeat(longest[faces] / mm, len(bary)))
    return np.concatenate(pts), np.concatenate(owner), np.concatenate(bound)


def closest_points(body_verts, body_faces, query, k=8, chunk=16384, spacing=None, query_normals=None):
    """Closest point on the body surface for every query point.

    Candidate faces are the owners of the k nearest surface samples (cKDTree over ``_face_samples``, about
    one sample per ``spacing``, by default the median edge length); the exact point–triangle distance picks
    the best. The nearest sample's own face is always a candidate, so the distance found exceeds the true
    one by at most the sampling bound (≤ ``spacing``); with k candidates it is exact nearly everywhere.
    With ``query_normals``, candidate faces whose normal points against the query's are used only when no
    candidate faces the same way (thin parts: the near side of a finger, not the far one).
    """
    body_verts = np.asarray(body_verts, dtype=np.float64)
    body_faces = np.asarray(body_faces, dtype=np.int64)
    query = np.asarray(query, dtype=np.float64)
    tri = body_verts[body_faces]
    if spacing is None:
        spacing = float(np.median(np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1))) or 1e-3
    samples, owner, _ = _face_samples(tri, spacing)
    tree = cKDTree(samples)
    if query_normals is not None:
        query_normals = np.asarray(query_normals, dtype=np.float64)
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    k = min(k, len(samples))
    n = len(query)
    face = np.empty(n, dtype=np.int64)
    bary = np.empty((n, 3))
    point = np.empty((n, 3))
    dist = np.empty(n)
    for lo in range(0, n, chunk):
        q = query[lo:lo + chunk]
        _, cand = tree.query(q, k=k, workers=-1)
        cand = owner[cand.reshape(len(q), k)]
        t = tri[cand]  # m×k×3×3
        pts, bc = closest_points_on_triangles(q[:, None, :], t[..., 0, :], t[..., 1, :], t[..., 2, :])
        diff = pts - q[:, None]
        d2 = np.einsum("mki,mki->mk", diff, diff)
        score = d2
        if query_normals is not None:
            against = np.einsum("mi,mki->mk", query_normals[lo:lo + chunk], face_normals[cand]) < 0
            score = d2 + np.where(against, d2.max() + 1.0, 0.0)
        best = np.argmin(score, axis=1)
        r = np.arange(len(q))
        face[lo:lo + chunk], bary[lo:lo + chunk], point[lo:lo + chunk] = cand[r, best], bc[r, best], pts[r, best]
        dist[lo:lo + chunk] = np.sqrt(d2[r, best])
    return Correspondence(face, bary, point, dist)


def vertex_correspondence(body_verts, body_faces, verts):
    """The correspondence of a clothed mesh that *is* the body displaced (same vertices, same order): vertex i's body
    point is body vertex i. No closest-point search, so a hand resting on the chest keeps the hand's weights."""
    body_verts = np.asarray(body_verts, dtype=np.float64)
    body_faces = np.asarray(body_faces)
    n = len(body_verts)
    face = np.zeros(n, np.int64)
    corner = np.zeros(n, np.int64)
    for c in range(3):  # any face holding the vertex, and the vertex's corner in it
        face[body_faces[:, c]] = np.arange(len(body_faces))
        corner[body_faces[:, c]] = c
    bary = np.zeros((n, 3))
    bary[np.arange(n), corner] = 1.0
    verts = np.asarray(verts, dtype=np.float64)
    return Correspondence(face, bary, body_verts.copy(), np.linalg.norm(verts - body_verts, axis=1))

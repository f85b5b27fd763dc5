"""Triangle-mesh utilities shared by the core stages: normals, unique edges, adjacency and the one Laplacian
(numpy and scipy.sparse)."""

import numpy as np
import scipy.sparse


def vertex_normals(verts, faces):
    """Area-weighted unit vertex normals (V, 3); zero for vertices no face uses."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 × area
    idx = f.reshape(-1)
    n = np.stack([np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=len(v)) for c in range(3)], 1)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def face_normals(verts, faces):
    """Unit face normals (F, 3) (zero for degenerate faces)."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)


def unique_edges(faces):
    """The mesh's edges (E×2, smaller index first, sorted), each once."""
    f = np.asarray(faces, dtype=np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(hi.max()) + 1 if len(hi) else 1
    key = np.unique(lo * n + hi)  # one integer key per edge: a 1-D unique is far faster than unique(axis=0)
    return np.stack([key // n, key % n], axis=1)


def adjacency(edges, n, weights=None, dtype=np.float64):
    """Symmetric sparse n×n adjacency (CSR) of undirected ``edges`` (E×2, each once), weight 1 or ``weights`` (E,)."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.ones(len(e), dtype) if weights is None else np.asarray(weights, dtype)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    return scipy.sparse.csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n))


def laplacian(edges, n, weights=None):
    """Graph Laplacian D − A (sparse n×n) of undirected ``edges`` with per-edge ``weights`` (uniform when None)."""
    A = adjacency(edges, n, weights)
    deg = np.asarray(A.sum(axis=1)).ravel()
    return scipy.sparse.diags(deg) - A


def neighbour_mean_operator(faces, n_verts):
    """Sparse row-normalised adjacency (V×V) of a triangle mesh: (M @ x)[v] = mean of v's neighbours."""
    A = adjacency(unique_edges(faces), n_verts, dtype=np.float32)
    deg = np.asarray(A.sum(axis=1)).ravel()
    isolated = deg == 0
    A = A + scipy.sparse.diags(isolated.astype(np.float32))  # isolated vertices keep their value
    deg[isolated] = 1
    return scipy.sparse.diags((1.0 / deg).astype(np.float32)) @ A

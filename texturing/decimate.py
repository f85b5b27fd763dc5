"""Bring a mesh to a target face count while keeping its silhouette, carrying per-vertex attributes along.

Decimation is quadric edge collapse (``fast_simplification``, the Fast-Quadric-Mesh-Simplification library;
MIT; a ~0.2–0.35 MB wheel for linux-x64, windows-x64 and macos-arm64). Attributes are then transferred from
the *original* surface: each new vertex finds its closest point on the original mesh (restricted to faces
that face the same way, so thin parts such as fingers do not pick up the other side), and

- skin weights: the barycentric blend of that face's three sparse (K=4) rows, pruned back to the
  ``max_influences`` largest and renormalised to sum 1 (unused slots: joint 0 with weight 0);
- vertex colours (sRGB in [0, 1]): barycentric blend in linear light, encoded back to sRGB.

Everything is vectorised numpy/scipy; no loops over vertices.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from ..geometry.colour import linear_to_srgb, srgb_to_linear
from ..geometry.mesh import vertex_normals
from ..geometry.proximity import closest_points

from .tuning import DECIMATE_AGGRESSIVENESS, DEFAULT_TARGET_FACES


@dataclass
class DecimatedMesh:
    verts: np.ndarray               # (V', 3) float64
    faces: np.ndarray               # (F', 3) int32
    skin_indices: np.ndarray = None  # (V', K) int32 or None
    skin_weights: np.ndarray = None  # (V', K) float32 or None
    vertex_colors: np.ndarray = None  # (V', 3) float32 sRGB or None
    source_face: np.ndarray = None   # (V',) int64: face of the original mesh each new vertex was taken from
    source_bary: np.ndarray = None   # (V', 3) float64: barycentric coordinates in that face
    source_distance: np.ndarray = None  # (V',) float64: distance to the original surface


# ---------------------------------------------------------------------------------- surface queries


def closest_points_on_mesh(points, verts, faces, point_normals=None):
    """For each point, the closest point on the mesh (the rigging core's exact search), preferring faces that
    face the same way as ``point_normals``. Returns (face index (N,), barycentric (N, 3), distance (N,))."""
    c = closest_points(verts, faces, points, query_normals=point_normals)
    return c.face, c.bary, c.distance


# ------------------------------------------------------------------------------- attribute transfer


def blend_sparse_weights(corner_indices, corner_weights, bary, max_influences=4):
    """Blend sparse skin weights of triangle corners.

    corner_indices, corner_weights: (N, 3, K) joint indices / weights of each corner; bary: (N, 3).
    Returns (N, max_influences) int32 indices and float32 weights, largest first, rows summing to 1.
    """
    n, _, k = corner_indices.shape
    idx = corner_indices.reshape(n, 3 * k).astype(np.int64)
    w = (corner_weights.astype(np.float64) * bary[:, :, None]).reshape(n, 3 * k)
    # merge duplicate joints per row: sort each row by joint, sum each run of equal joints into its first slot
    order = np.argsort(idx, axis=1, kind="stable")
    idx = np.take_along_axis(idx, order, axis=1)
    w = np.take_along_axis(w, order, axis=1)
    m = 3 * k
    flat_i = idx.reshape(-1)
    new_run = np.ones(n * m, dtype=bool)
    new_run[1:] = flat_i[1:] != flat_i[:-1]
    new_run[::m] = True  # every row starts a run
    starts = np.flatnonzero(new_run)
    run_total = np.zeros(n * m)
    run_total[starts] = np.maximum(np.add.reduceat(w.reshape(-1), starts), 0.0)
    run_total = run_total.reshape(n, m)
    top = np.argsort(-run_total, axis=1, kind="stable")[:, :max_influences]
    out_w = np.take_along_axis(run_total, top, axis=1)
    out_i = np.take_along_axis(idx, top, axis=1)
    s = out_w.sum(axis=1, keepdims=True)
    bad = s[:, 0] <= 0
    out_w = out_w / np.where(bad[:, None], 1.0, s)
    if np.any(bad):  # no weight at all: bind to the first influence of the nearest corner
        c = np.argmax(bary[bad], axis=1)
        out_i[bad, 0] = corner_indices[bad][np.arange(int(bad.sum())), c, 0]
        out_w[bad] = 0.0
        out_w[bad, 0] = 1.0
    out_i = np.where(out_w > 0, out_i, 0)
    return out_i.astype(np.int32), out_w.astype(np.float32)


def blend_vertex_colors(corner_colors, bary):
    """Barycentric blend of sRGB corner colours (N, 3, C) in linear light; returns sRGB float32 (N, C)."""
    lin = srgb_to_linear(corner_colors)
    return linear_to_srgb(np.einsum("nk,nkc->nc", bary, lin)).astype(np.float32)


# ------------------------------------------------------------------------------------------ decimate


def decimate(verts, faces, target_faces=DEFAULT_TARGET_FACES, skin_indices=None, skin_weights=None,
             vertex_colors=None, max_influences=4, aggressiveness=DECIMATE_AGGRESSIVENESS, progress=None):
    """Quadric decimation to about ``target_faces`` faces, attributes carried to the new vertices.

    A mesh that already has at most ``target_faces`` faces is returned unchanged (attributes copied).
    """
    import fast_simplification

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError("Decimation needs a triangle mesh: vertices (V, 3) and faces (F, 3).")
    if int(target_faces) < 4:
        raise InputError(f"The target face count must be at least 4 (got {target_faces}).")
    if (skin_indices is None) != (skin_weights is None):
        raise InputError("Skin indices and skin weights must be given together.")

    def report(frac, stage):
        if progress is not None:
            progress(frac, stage)

    if len(faces) <= target_faces:
        n = len(verts)
        return DecimatedMesh(
            verts=verts.copy(), faces=faces.astype(np.int32),
            skin_indices=None if skin_indices is None else np.asarray(skin_indices, np.int32).copy(),
            skin_weights=None if skin_weights is None else np.asarray(skin_weights, np.float32).copy(),
            vertex_colors=None if vertex_colors is None else np.asarray(vertex_colors, np.float32).copy(),
            source_face=None, source_bary=None, source_distance=np.zeros(n))

    report(0.0, "Decimating")
    new_v, new_f = fast_simplification.simplify(verts, faces, target_count=int(target_faces),
                                                agg=float(aggressiveness))
    new_v = np.asarray(new_v, dtype=np.float64)
    new_f = np.asarray(new_f, dtype=np.int64)
    # drop vertices no face uses (the library keeps none, but be safe) and degenerate faces
    new_f = new_f[(new_f[:, 0] != new_f[:, 1]) & (new_f[:, 1] != new_f[:, 2]) & (new_f[:, 0] != new_f[:, 2])]
    used, inv = np.unique(new_f, return_inverse=True)
    new_v = new_v[used]
    new_f = inv.reshape(-1, 3)
    report(0.5, "Transferring vertex attributes")

    fidx, bary, dist = closest_points_on_mesh(new_v, verts, faces, point_normals=vertex_normals(new_v, new_f))
    corners = faces[fidx]  # (V', 3)
    out = DecimatedMesh(verts=new_v, faces=new_f.astype(np.int32), source_face=fidx, source_bary=bary,
                        source_distance=dist)
    if skin_indices is not None:
        si = np.asarray(skin_indices)
        sw = np.asarray(skin_weights)
        out.skin_indices, out.skin_weights = blend_sparse_weights(si[corners], sw[corners], bary, max_influences)
    if vertex_colors is not None:
        out.vertex_colors = blend_vertex_colors(np.asarray(vertex_colors)[corners], bary)
    report(1.0, "Decimated")
    return out


def decimate_character(character, target_faces=DEFAULT_TARGET_FACES, progress=None):
    """A copy of a ``rigging.character.Character`` decimated to about ``target_faces`` faces.

    UVs and texture are dropped (they belong to the old topology); rebuild them with ``uv_atlas``/``bake``.
    """
    d = decimate(character.rest_verts, character.faces, target_faces, character.skin_indices,
                 character.skin_weights, character.vertex_colors, progress=progress)
    meta = dict(character.metadata)
    meta["decimation"] = {"source_faces": int(len(character.faces)), "faces": int(len(d.faces)),
                          "max_surface_distance": float(np.max(d.source_distance)) if len(d.verts) else 0.0}
    return replace(character, rest_verts=d.verts, faces=d.faces, skin_indices=d.skin_indices,
                   skin_weights=d.skin_weights, vertex_colors=d.vertex_colors, loop_uvs=None, texture=None,
                   metadata=meta)

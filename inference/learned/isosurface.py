"""Surface extraction from an occupancy field: coarse-to-fine evaluation, marching cubes, clean-up.

The field is sampled on the nodes of a (R+1)³ lattice over [-1, 1]³ (spacing 2/R). Evaluation starts on a
coarse lattice (step R/start) and, level by level, halves the step only inside cells whose corners
straddle the iso level (optionally also cells with a corner within ``band`` of it, and a one-cell dilation
on the coarsest levels to catch thin parts). Nodes of cells that are not refined are filled by trilinear
interpolation of their cell's corners, which keeps every such cell on one side of the iso level, so
marching cubes emits triangles only where every corner was evaluated: where the field is resolved by the
coarse levels, the mesh equals the dense-grid mesh triangle for triangle.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import CancelledError, ModelError


@dataclass
class Surface:
    vertices: np.ndarray  # (V, 3) float32, in the field's space
    faces: np.ndarray  # (F, 3) int32, counter-clockwise seen from outside
    stats: dict = field(default_factory=dict)
    colours: np.ndarray = None  # (V, 3) float32 in [0, 1], when queried


def _upsample(coarse):
    """Trilinear upsampling of an (m+1)³ node lattice to (2m+1)³."""
    a = coarse
    for axis in range(3):
        shape = list(a.shape)
        shape[axis] = 2 * shape[axis] - 1
        out = np.empty(shape, a.dtype)
        even = [slice(None)] * 3
        even[axis] = slice(0, None, 2)
        out[tuple(even)] = a
        odd = [slice(None)] * 3
        odd[axis] = slice(1, None, 2)
        lo = [slice(None)] * 3
        lo[axis] = slice(0, -1)
        hi = [slice(None)] * 3
        hi[axis] = slice(1, None)
        out[tuple(odd)] = 0.5 * (a[tuple(lo)] + a[tuple(hi)])
        a = out
    return a


def _cell_extrema(v):
    """Per-cell min and max over the 8 corners of an (m+1)³ node lattice → two m³ arrays."""
    lo = np.minimum(v[:-1], v[1:])
    hi = np.maximum(v[:-1], v[1:])
    lo = np.minimum(lo[:, :-1], lo[:, 1:])
    hi = np.maximum(hi[:, :-1], hi[:, 1:])
    lo = np.minimum(lo[:, :, :-1], lo[:, :, 1:])
    hi = np.maximum(hi[:, :, :-1], hi[:, :, 1:])
    return lo, hi


def _dilate(cells):
    out = cells.copy()
    for axis in range(3):
        src = out.copy()
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(1, None), slice(0, -1)
        out[tuple(a)] |= src[tuple(b)]
        out[tuple(b)] |= src[tuple(a)]
    return out


def _cells_to_nodes(cells):
    """Nodes (on the lattice of half the step) touched by the given cells: (2m+1)³ bool."""
    m = cells.shape[0]
    nodes = np.zeros((2 * m + 1,) * 3, bool)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                nodes[i:i + 2 * m:2, j:j + 2 * m:2, k:k + 2 * m:2] |= cells
    return nodes


def lattice_points(index, resolution, lo=-1.0, hi=1.0):
    """Coordinates (N, 3) float32 of node indices (N, 3) of the (R+1)³ lattice over [lo, hi]³."""
    return (lo + np.asarray(index, np.float32) * np.float32((hi - lo) / resolution)).astype(np.float32)


def evaluate_grid(occupancy, resolution=256, start=32, iso=0.5, band=0.0, dilate_levels=1,
                  dense=False, progress=None, cancel=None):
    """Sample ``occupancy`` (points (N, 3) → (N,)) on the (R+1)³ lattice, coarse to fine.

    Returns (values (R+1)³ float32, stats). ``dense=True`` evaluates every node (the reference result).
    """
    if resolution & (resolution - 1) or start & (start - 1) or start > resolution:
        raise ValueError("resolution and start must be powers of two with start <= resolution")
    t0 = time.perf_counter()
    query_time = 0.0
    evaluated = 0

    def run(idx, m):
        nonlocal query_time, evaluated
        t = time.perf_counter()
        vals = np.asarray(occupancy(lattice_points(idx, m)), np.float32).reshape(-1)
        query_time += time.perf_counter() - t
        evaluated += len(idx)
        if vals.shape[0] != len(idx):
            raise ModelError(f"The occupancy model returned {vals.shape[0]} values for {len(idx)} points")
        if not np.all(np.isfinite(vals)):
            raise ModelError("The occupancy model returned NaN or infinite values")
        return vals

    if dense:
        n = resolution + 1
        idx = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
        values = np.empty(n ** 3, np.float32)
        step = 1 << 20
        for s in range(0, len(idx), step):
            if cancel is not None and cancel():
                raise CancelledError()
            values[s:s + step] = run(idx[s:s + step], resolution)
            if progress:
                progress(min(1.0, (s + step) / len(idx)), "Surface")
        values = values.reshape(n, n, n)
    else:
        m = start
        n = m + 1
        idx = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
        values = run(idx, m).reshape(n, n, n)
        level, levels = 0, int(np.log2(resolution // start))
        while m < resolution:
            if cancel is not None and cancel():
                raise CancelledError()
            lo, hi = _cell_extrema(values)
            cells = (lo <= iso) & (hi > iso)
            if band > 0:
                cells |= (hi > iso - band) & (lo < iso + band)
            if level < dilate_levels:
                cells = _dilate(cells)
            fine = _upsample(values)
            need = _cells_to_nodes(cells)
            need[::2, ::2, ::2] = False  # already evaluated on this level
            nidx = np.argwhere(need)
            if len(nidx):
                fine[need] = run(nidx, 2 * m)
            values, m = fine, 2 * m
            level += 1
            if progress:
                progress(level / levels, "Surface")
    stats = {"resolution": resolution, "points_evaluated": int(evaluated),
             "dense_points": int((resolution + 1) ** 3),
             "fraction_of_dense": evaluated / float((resolution + 1) ** 3),
             "query_s": query_time, "total_s": time.perf_counter() - t0}
    return values, stats


def mesh_from_values(values, iso=0.5, lo=-1.0, hi=1.0, min_piece_fraction=0.05):
    """Marching cubes at ``iso`` (inside = above), outward winding, small pieces dropped."""
    from skimage import measure

    if not (values.max() > iso):
        raise ModelError("The occupancy model found no surface: no point of the field is above "
                         f"{iso} (empty occupancy). Check the mask and that the PIFu files are the geometry net.")
    if not (values.min() <= iso):
        raise ModelError(f"The occupancy field is above {iso} everywhere: the model output is not a body.")
    res = values.shape[0] - 1
    verts, faces, _, _ = measure.marching_cubes(values, iso, allow_degenerate=False)
    verts = (lo + verts * ((hi - lo) / res)).astype(np.float32)
    faces = faces.astype(np.int32)
    faces, verts = remove_small_pieces(verts, faces, min_piece_fraction)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def signed_volume(verts, faces):
    v = verts.astype(np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def remove_small_pieces(verts, faces, min_fraction=0.05):
    """Keep the connected pieces with at least ``min_fraction`` of the largest piece's faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nv = len(verts)
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(nv, nv))
    _, label = connected_components(graph, directed=False)
    face_label = label[faces[:, 0]]
    counts = np.bincount(face_label)
    keep_label = counts >= max(1, min_fraction * counts.max())
    keep = keep_label[face_label]
    faces = faces[keep]
    used = np.zeros(nv, bool)
    used[faces.ravel()] = True
    remap = np.cumsum(used) - 1
    return remap[faces].astype(np.int32), verts[used]


def extract_surface(occupancy, resolution=256, start=32, iso=0.5, band=0.0, dilate_levels=1,
                    dense=False, min_piece_fraction=0.05, progress=None, cancel=None):
    """Occupancy callable → Surface in [-1, 1]³ (see the module docstring)."""
    values, stats = evaluate_grid(occupancy, resolution, start, iso, band, dilate_levels, dense,
                                  progress, cancel)
    t = time.perf_counter()
    verts, faces = mesh_from_values(values, iso, min_piece_fraction=min_piece_fraction)
    stats["marching_cubes_s"] = time.perf_counter() - t
    return Surface(verts, faces, stats)

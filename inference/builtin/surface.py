"""Built-in path, step 2: shape the fitted body's surface so that its silhouette from the photo camera matches the
person mask (loose garments, skirts, coats, hair), keeping the body's clean manifold mesh (same topology, so the
shared weight transfer rigs it like any clothed mesh).

Method (vectorised numpy + one sparse solve per round):
1. Rasterise the mesh from the photo camera (z-buffer, ``raster.rasterize``) at a working resolution.
2. Rim vertices are those on the outline of the rendered silhouette: their normal is nearly perpendicular to the
   view ray, they lie within ~1.5 px of the outline and the pixels just outside them (along their 2D outward
   normal) are background of the render. For each, march outwards along that normal through the person mask:
   the target offset is the distance to the mask's edge; when the march enters the rendered body again first
   (the gap between two legs under a skirt, between an arm and the torso inside a coat), half the gap, so both
   sides meet in the middle. A rim vertex outside the mask gets a negative offset (the distance back into it).
3. The offsets become image-plane displacements at the vertex's depth and are spread over the whole mesh by a
   Laplacian-regularised least-squares solve (soft constraints on the rim vertices, a weak pull to zero
   elsewhere), so front and back follow smoothly and no vertex moves alone (no spikes).
   Small features (fingers, toes, eyes: ``rigid``) get stiff edges so their tiny triangles move as blocks; after
   the rounds, any face that still folded over has the displacement around it relaxed (``_unfold``).
4. After the rounds, depth: the outward growth of each rim is interpolated over the surface the same way and
   applied along the view axis to the front and back (``DEPTH_RATIO`` × the growth), so a skirt or coat gets a
   rounded cross-section instead of a flat extrusion; rim vertices (view-perpendicular normals) do not move in
   depth, so the silhouette is kept.

``shape_surface(verts, faces, mask, camera)`` returns a :class:`ClothedSurface` with the new vertices, the same
faces and the numbers (silhouette IoU before/after at the working resolution, displacement statistics).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import CancelledError
from ...geometry.camera import project, scaled_camera, unproject_offset
from ...geometry.image import downscale_mask, nearest_or_zero
from ...geometry.raster import iou, rasterize
from ...geometry.mesh import face_normals, laplacian, unique_edges, vertex_normals
from .tuning import (ANCHOR, DEPTH_RATIO, FRAME_MARGIN_PX, MAX_OFFSET_FRAC, MIN_OFFSET_PX, RIGID_CONSTRAINED,
                     RIGID_STIFFNESS, RIM_AHEAD_PX, RIM_COS, RIM_NEAR_PX, ROUNDS, SMOOTH, UNFOLD_ITERATIONS, WORK_SIDE)


@dataclass
class ClothedSurface:
    verts: np.ndarray            # (V, 3) camera frame, same indexing as the body
    faces: np.ndarray            # (F, 3)
    displacement: np.ndarray     # (V, 3) verts - body verts
    numbers: dict = field(default_factory=dict)



_DISK2 = np.add.outer(np.arange(-RIM_NEAR_PX, RIM_NEAR_PX + 1) ** 2,
                      np.arange(-RIM_NEAR_PX, RIM_NEAR_PX + 1) ** 2) <= RIM_NEAR_PX ** 2


def _rim_targets(verts, normals, faces, mask, cam, max_px, dist_to_mask, owner=None, vpart=None):
    """Rim vertex indices, their 2D outward normals and target offsets (px, signed) at the working scale.
    ``dist_to_mask``: each pixel's distance to the mask (0 inside it). ``owner`` (H×W part index, -1 = nobody's)
    and ``vpart`` (V part index): a vertex grows only through the person pixels its own part owns."""
    from scipy.ndimage import binary_erosion

    H, W = mask.shape
    uv, z = project(verts, cam)
    sil = rasterize(uv, z, faces, H, W, coverage_only=True)
    view = -verts / np.maximum(np.linalg.norm(verts, axis=1, keepdims=True), 1e-12)
    cosv = np.einsum("vc,vc->v", normals, view)
    n2 = np.stack([normals[:, 0], -normals[:, 1]], axis=1)
    # perspective: the image-plane outward direction is the normal's projection; fine for rim vertices
    l2 = np.linalg.norm(n2, axis=1)
    cand = (np.abs(cosv) < RIM_COS) & (l2 > 1e-6)
    idx = np.nonzero(cand)[0]
    n2 = n2[idx] / l2[idx, None]
    p = uv[idx]
    # within 2 px (Euclidean) of the render's outline: not in the render eroded by a radius-2 disk
    near = ~nearest_or_zero(binary_erosion(sil, _DISK2, border_value=1), p)
    ahead = np.stack([p + n2 * s for s in RIM_AHEAD_PX], axis=1)
    free = ~nearest_or_zero(sil, ahead).any(axis=1)
    # a rim outside the photo (a body cut off at the frame edge) has no silhouette to follow: it keeps the body's
    inside = ((p[:, 0] >= FRAME_MARGIN_PX) & (p[:, 0] <= W - FRAME_MARGIN_PX) & (p[:, 1] >= FRAME_MARGIN_PX)
              & (p[:, 1] <= H - FRAME_MARGIN_PX))
    keep = near & free & inside
    idx, n2, p = idx[keep], n2[keep], p[keep]
    steps = np.arange(1, int(max_px) + 1, dtype=np.float64)
    ray = p[:, None, :] + n2[:, None, :] * steps[None, :, None]            # N×S×2
    m = nearest_or_zero(mask, ray)
    if owner is not None:
        m &= nearest_or_zero(owner, ray) == vpart[idx][:, None]
    q = nearest_or_zero(sil, ray)
    inside_mask_here = nearest_or_zero(mask, p[:, None, :])[:, 0]
    S = len(steps)
    first_out = np.where((~m).any(axis=1), np.argmax(~m, axis=1), S)     # first step outside the mask
    left = np.cumsum(~q, axis=1) > 0
    hit = q & np.concatenate([np.zeros((len(q), 1), bool), left[:, :-1]], axis=1)
    first_hit = np.where(hit.any(axis=1), np.argmax(hit, axis=1), S)
    grow = np.where(first_hit < first_out, 0.5 * steps[np.minimum(first_hit, S - 1)],
                    steps[np.minimum(first_out, S - 1)] - 1.0)
    grow = np.where((first_out >= S) & (first_hit >= S), 0.0, grow)        # nothing found in range: no pull
    # rim vertices outside the mask: back along the inward normal to the mask
    back = nearest_or_zero(dist_to_mask, p)
    offset = np.where(inside_mask_here, np.maximum(grow, 0.0), -back)
    if owner is not None:  # a rim lying over another part's pixels (tucked behind it) is left where it is
        offset = np.where(inside_mask_here & (nearest_or_zero(owner, p[:, None, :])[:, 0] != vpart[idx]), 0.0, offset)
    return idx, n2, offset, uv, z, sil


def _solve(L, n, idx, targets, weight=1.0):
    """Displacement field (n×k) minimising ‖D[idx] - targets‖² + SMOOTH·tr(DᵀLD) + ANCHOR‖D‖²."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    w = np.zeros(n)
    w[idx] = weight
    A = (SMOOTH * L + sp.diags(w + ANCHOR)).tocsc()
    b = np.zeros((n, targets.shape[1]))
    b[idx] = targets * weight
    lu = splu(A)
    return lu.solve(b)


def _unfold(verts0, V, faces, L, iterations=UNFOLD_ITERATIONS):
    """Relax the displacement around faces that folded over (normal reversed against the body's): each vertex of a
    folded face takes the mean displacement of its neighbours, a few times. Returns (verts, faces fixed)."""
    import scipy.sparse as sp

    n0 = face_normals(verts0, faces)
    A = sp.diags(L.diagonal()) - L                      # weighted adjacency
    deg = np.maximum(np.asarray(A.sum(axis=1)).ravel(), 1e-12)
    D = V - verts0
    first = None
    for _ in range(iterations):
        bad = np.einsum("fc,fc->f", n0, face_normals(verts0 + D, faces)) < 0
        if first is None:
            first = int(bad.sum())
        if not bad.any():
            break
        idx = np.unique(faces[bad])
        grow = np.zeros(len(V), bool)
        grow[idx] = True
        grow = grow | (np.asarray(A @ grow.astype(np.float64)).ravel() > 0)   # one ring around them too
        mean = (A @ D) / deg[:, None]
        D[grow] = mean[grow]
    return verts0 + D, first or 0


def working_grid(mask, camera, work_side=WORK_SIDE):
    """The working raster of a photo-sized ``mask``: (camera scaled to it, the mask downscaled, the person's height
    in its pixels)."""
    Hp, Wp = mask.shape
    s = min(1.0, float(work_side) / max(Hp, Wp))
    H, W = max(1, int(round(Hp * s))), max(1, int(round(Wp * s)))
    m = downscale_mask(mask, H, W)
    rows = np.nonzero(m.any(axis=1))[0]
    person_px = float(rows[-1] - rows[0] + 1) if len(rows) else float(H)
    return scaled_camera(camera, W, H), m, person_px


def part_layout(verts, faces, parts, mask, camera, work_side=WORK_SIDE):
    """The body's parts in the photo at the working raster: (part label per pixel, -1 empty; the person pixels'
    owners, ``body_parts.owner_map``; the working camera, mask and person height)."""
    from ...rigging.body.parts import owner_map

    cam, m, person_px = working_grid(mask, camera, work_side)
    uv, z = project(np.asarray(verts, dtype=np.float64), cam)
    faces = np.asarray(faces, dtype=np.int64)
    fid, _, _ = rasterize(uv, z, faces, cam["height"], cam["width"])
    fpart = np.asarray(parts)[faces[:, 0]]
    labels = np.where(fid >= 0, fpart[np.maximum(fid, 0)], -1)
    return labels, owner_map(fid, fpart, m, person_px), cam, m, person_px


def shape_surface(verts, faces, mask, camera, options=None, progress=None, cancel=None, rigid=None, parts=None,
                  owner=None):
    """Deform ``verts`` (camera frame, see ``camera.py``) so their silhouette matches ``mask`` (photo resolution).

    ``rigid`` (V bool, optional): small features (fingers, toes, eyes) that should move as a block with their
    surroundings: they get no silhouette constraints and stiff edges (``RIGID_STIFFNESS``), so their small
    triangles never fold. ``parts`` (V part index, ``body_parts.vertex_parts``): each part follows only the person
    pixels it owns (``body_parts.owner_map`` from ``verts`` as given, or ``owner`` when given: the working raster's
    owners from :func:`part_layout`, e.g. with a garment's pixels taken out), so limbs touching the body stay apart.
    """
    from scipy.ndimage import distance_transform_edt

    t0 = time.perf_counter()
    options = dict(options or {})
    verts0 = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    mask = np.asarray(mask, dtype=bool)
    work_side = float(options.get("work_side", WORK_SIDE))
    cam, m, person_px = working_grid(mask, camera, work_side)
    H, W = m.shape
    dist_to_mask = distance_transform_edt(~m).astype(np.float32)
    max_px = max(MIN_OFFSET_PX, int(MAX_OFFSET_FRAC * person_px))
    n = len(verts0)
    rigid = np.zeros(n, bool) if rigid is None else np.asarray(rigid, dtype=bool)
    k = np.where(rigid, RIGID_STIFFNESS, 1.0)
    E = unique_edges(faces)
    L = laplacian(E, n, np.maximum(k[E[:, 0]], k[E[:, 1]]))
    vpart = None
    if parts is not None:
        vpart = np.asarray(parts)
        if owner is None:
            owner = part_layout(verts0, faces, vpart, mask, camera, work_side)[1]
    V = verts0.copy()
    iou_before = None
    rounds = int(options.get("rounds", ROUNDS))
    last_rim = None
    for r in range(rounds):
        if cancel is not None and cancel():
            raise CancelledError("Cancelled.")
        if progress is not None:
            progress(r / (rounds + 1), "Shaping the clothed surface")
        N = vertex_normals(V, faces)
        idx, n2, offset, uv, z, sil = _rim_targets(V, N, faces, m, cam, max_px, dist_to_mask, owner, vpart)
        if not RIGID_CONSTRAINED:
            free = ~rigid[idx]
            idx, n2, offset = idx[free], n2[free], offset[free]
        if iou_before is None:
            iou_before = iou(sil, m)
        last_rim = idx
        if not len(idx):
            break
        # image-plane displacement at each rim vertex's depth
        target = unproject_offset(n2 * offset[:, None], z[idx], cam)
        D = _solve(L, n, idx, target)
        D[:, 2] = 0.0
        # do not let one round move anything further than the largest target
        lim = np.abs(offset).max() * z.max() / cam["focal_px"] + 1e-9
        norm = np.linalg.norm(D, axis=1, keepdims=True)
        D *= np.minimum(1.0, lim / np.maximum(norm, 1e-12))
        # keep the mesh's depth ordering: displacement is in the camera's image plane, scaled with depth
        V = V + D
    # depth: interpolate the rims' outward growth over the surface, apply it to front and back
    N0 = vertex_normals(verts0, faces)
    lateral = V - verts0
    depth_ratio = float(options.get("depth_ratio", DEPTH_RATIO))
    if last_rim is not None and len(last_rim) and depth_ratio > 0:
        view0 = -verts0 / np.maximum(np.linalg.norm(verts0, axis=1, keepdims=True), 1e-12)
        cosv = np.einsum("vc,vc->v", N0, view0)
        rim = np.nonzero((np.abs(cosv) < RIM_COS) & ~rigid)[0]
        growth = np.einsum("vc,vc->v", lateral[rim], N0[rim])
        E = _solve(L, n, rim, growth[:, None])[:, 0]
        # along the view axis (camera z): front vertices towards the camera, back ones away
        dz = depth_ratio * E * cosv
        V = V + view0 * dz[:, None]
    V, n_unfolded = _unfold(verts0, V, faces, L)
    if progress is not None:
        progress(rounds / (rounds + 1), "Shaping the clothed surface")
    uv, z = project(V, cam)
    sil = rasterize(uv, z, faces, H, W, coverage_only=True)
    disp = V - verts0
    numbers = {
        "surface_iou_before": float(iou_before) if iou_before is not None else None,
        "surface_iou_after": iou(sil, m),
        "max_displacement_m": float(np.linalg.norm(disp, axis=1).max()),
        "mean_displacement_m": float(np.linalg.norm(disp, axis=1).mean()),
        "folded_faces_relaxed": n_unfolded,
        "surface_seconds": time.perf_counter() - t0,
        "work_size": (W, H),
    }
    if progress is not None:
        progress(1.0, "Shaping the clothed surface")
    return ClothedSurface(verts=V, faces=faces, displacement=disp, numbers=numbers)

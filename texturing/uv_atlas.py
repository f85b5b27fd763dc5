"""UV atlas with xatlas, tuned for speed and texel use, returned per face corner on the original vertices.

xatlas cuts the mesh into charts and splits vertices along the seams; its ``vmapping`` says which original
vertex each new one came from. We keep the mesh as it is (original vertices, so topology and skin weights
are untouched) and return the UVs per face corner, (F, 3, 2), which is how Blender stores them (per loop).

Speed and cancelling (measured on this shared 2-core machine, 40 k-face body from marching cubes +
decimation): xatlas with default options takes 6-9 s, almost all of it growing and parametrising charts, in
one native call that holds the GIL and reads no cancel flag; its cost grows faster than linearly with the
size of the pieces it works on. So:
- the mesh is cut into spatially compact parts of at most ``max_part_faces`` (1500) faces (recursive median
  cuts along the longest axis; the cuts become chart seams), charted a few parts per xatlas call
  (``_chart_parts``: each call ~0.1 s, the job's progress and so its cancel flag checked between calls);
- the chart area is capped at ``max_chart_area_fraction`` (1/96) of the surface;
- the charts are then packed together (``add_uv_mesh``: packing only, 0.05-0.3 s a call on the loaded
  machine at 2048²).
The charting was one call of 2-4.5 s (6000-face parts, all at once); now no call exceeds ~0.2 s at 20 k
faces / 1024² and ~0.3 s (the final packs) at 40 k / 2048², for the same texel use and stretch (h26 report).
The trade against texel use (fraction of the square texture covered by triangles, at a 4 px gutter at
2048²), measured with the parts in one call: cap 1/128 → 0.43, 1/96 → 0.46, 1/64 → 0.50 at twice the time.

Packing uses a padding of ``padding_texels`` (2, or 1 above 2048²; xatlas then leaves at least twice that
between charts) at an atlas side chosen so that this is ``2 * gutter_px`` texels of the final
``texture_size``: a ``gutter_px`` gutter fits around every chart before a neighbour's gutter starts.
xatlas only approximates the requested side, so the charts are repacked until the side is within 15 %
below the target (or, failing that, repacked with one more texel of padding, which always fits). The
packing resolution is about a quarter to a third of the texture size, which keeps packing cheap.

The atlas keeps xatlas's aspect ratio inside the unit square (the longer side spans [0, 1]), so texels are
square. UV origin is bottom-left (Blender/glTF).
"""

import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import InputError, InternalError

from .tuning import (AIM_GROW, AIM_SHRINK, CHART_MAX_ITERATIONS, GUTTER_PX, MAX_CHART_AREA_FRACTION, MAX_PART_FACES,
                     PACK_OVERSHOOT as _PACK_OVERSHOOT, PADDING_LARGE_ABOVE, PADDING_TEXELS, PADDING_TEXELS_LARGE,
                     PADDING_TRIES, PIECE_PACK_SIDE, PIECE_SECONDS, REPACK_TRIES, SIDE_FROM)


@dataclass
class UVAtlas:
    loop_uvs: np.ndarray        # (F, 3, 2) float32, per face corner, UV origin bottom-left
    chart_of_face: np.ndarray   # (F,) int32 chart index of every face
    chart_count: int            # UV islands (faces joined through shared UV vertices)
    utilization: float          # fraction of the unit UV square covered by charts (xatlas's packing count)
    atlas_size: tuple           # (width, height) of xatlas's packed atlas, in its own texels
    texture_size: int           # the texture size the padding was chosen for
    chart_separation_px: float  # guaranteed chart-to-chart distance at texture_size, in texels
    seconds: float


def _chart_components(n_faces, out_indices):
    """Chart of every face: faces that share an xatlas output vertex (a UV vertex) are in one chart."""
    n_out = int(out_indices.max()) + 1 if out_indices.size else 0
    rows = np.repeat(np.arange(n_faces), 3)
    cols = n_faces + out_indices.reshape(-1).astype(np.int64)
    g = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n_faces + n_out,) * 2)
    _, labels = connected_components(g, directed=False)
    lab = labels[:n_faces]
    _, lab = np.unique(lab, return_inverse=True)
    return lab.astype(np.int32)


def match_faces(faces, vmapping, out_idx):
    """``out_idx`` (F, 3) arranged so that corner k of face f is a UV vertex of vertex ``faces[f, k]``.

    xatlas returns the faces in input order with their corners in place, so this is normally ``out_idx``
    itself. Should a version ever reorder faces or rotate their corners, each face is matched to the UV
    triangle over the same three vertices (whole triangles only, so none spans two charts); a face with no
    such triangle raises ``InternalError`` rather than getting UVs borrowed from other charts.
    """
    orig = vmapping[out_idx]
    bad = np.flatnonzero(np.any(orig != faces, axis=1))
    if len(bad) == 0:
        return out_idx
    key_in, key_out = np.sort(faces[bad], axis=1), np.sort(orig[bad], axis=1)
    order_in, order_out = np.lexsort(key_in.T[::-1]), np.lexsort(key_out.T[::-1])
    if not np.array_equal(key_in[order_in], key_out[order_out]):
        raise InternalError(f"The UV unwrapper (xatlas) returned {len(bad)} of {len(faces)} triangles over other "
                            "vertices than the mesh's; the UVs cannot be matched to the mesh.")
    dst, src = bad[order_in], bad[order_out]
    # for each corner of the mesh's face, the corner of the matched UV triangle over the same vertex
    same = orig[src][:, None, :] == faces[dst][:, :, None]          # (n, mesh corner, UV corner)
    corner = np.argmax(same, axis=2)
    out = out_idx.copy()
    out[dst] = np.take_along_axis(out_idx[src], corner, axis=1)
    return out


def _split_faces(centroids, max_part_faces):
    """Split faces into spatially compact parts of at most ``max_part_faces`` (recursive median cuts along
    the longest axis). Returns a list of face-index arrays."""
    parts, done = [np.arange(len(centroids))], []
    while parts:
        p = parts.pop()
        if len(p) <= max_part_faces:
            done.append(p)
            continue
        c = centroids[p]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = np.argsort(c[:, axis], kind="stable")
        half = len(p) // 2
        parts += [np.sort(p[order[:half]]), np.sort(p[order[half:]])]
    return done


def _chart_parts(xatlas, centred, faces, parts, chart_options, done):
    """Charts of every part, in world units, as (vmapping, out_idx, uvs): one UV vertex list (with its original
    vertex), the faces in input order on it, and the UVs at one common scale, ready to pack.

    xatlas charts a whole atlas in one native call that holds the GIL (Blender's UI waits too) and reads no
    cancel flag, so the parts go to it a few at a time: each call gets as many parts as the last call's
    seconds per face predict to fit in ``PIECE_SECONDS`` (one part at least, so the first call is one part),
    and ``done(fraction)`` (the job's progress, which checks its cancel flag) runs between calls. Several parts
    in one call still chart in parallel on xatlas's threads. Each call packs its charts only roughly (no
    rotation, a small atlas at a known texels per unit) to read them back at world scale, and its atlas is
    placed beside the previous calls' (xatlas's packing from UVs takes overlapping charts for one chart)."""
    vmapping, out_idx, uvs = [], np.empty((len(faces), 3), dtype=np.int64), []
    base, i, per_face, x0 = 0, 0, None, 0.0
    while i < len(parts):
        n = 1
        if per_face is not None:  # parts are about the same size (median cuts)
            n = max(1, int(PIECE_SECONDS / max(per_face * len(parts[i]), 1e-9)))
        group = parts[i:i + n]
        atlas, used_of, area = xatlas.Atlas(), [], 0.0
        for part in group:
            used, local = np.unique(faces[part], return_inverse=True)
            used_of.append(used)
            f_loc = local.reshape(-1, 3)
            t = centred[used].astype(np.float64)[f_loc]
            area += 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
            atlas.add_mesh(centred[used], f_loc.astype(np.uint32))
        po = xatlas.PackOptions()
        po.resolution, po.padding, po.bilinear, po.rotate_charts = 0, 1, False, False
        po.texels_per_unit = float(PIECE_PACK_SIDE / np.sqrt(max(area, 1e-30)))
        t0 = time.perf_counter()
        atlas.generate(chart_options, po)
        per_face = (time.perf_counter() - t0) / sum(len(p) for p in group)
        scale = np.array([atlas.width, atlas.height], dtype=np.float64) / po.texels_per_unit
        for j, (part, used) in enumerate(zip(group, used_of)):
            vm_j, idx_j, uv_j = atlas.get_mesh(j)
            vmapping.append(used[vm_j.astype(np.int64)])
            out_idx[part] = idx_j.astype(np.int64) + base
            uvs.append(uv_j.astype(np.float64) * scale + (x0, 0.0))
            base += len(vm_j)
        x0 += scale[0] + 2.0 / po.texels_per_unit  # each call's charts beside the last's: packing from UVs
        i += len(group)                              # merges charts that overlap, so none may
        done(i / len(parts))
    return np.concatenate(vmapping), out_idx, np.concatenate(uvs)


def build_atlas(verts, faces, texture_size=2048, gutter_px=GUTTER_PX, max_chart_area_fraction=MAX_CHART_AREA_FRACTION,
                padding_texels=None, rotate_charts=True, max_part_faces=MAX_PART_FACES, progress=None):
    """Charts + packing for a triangle mesh. Returns a ``UVAtlas`` (per-corner UVs on the original faces)."""
    import xatlas

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError("UV unwrapping needs a triangle mesh: vertices (V, 3) and faces (F, 3).")
    if texture_size < 16:
        raise InputError(f"The texture size must be at least 16 pixels (got {texture_size}).")
    t0 = time.perf_counter()
    if progress is not None:
        progress(0.0, "Unwrapping UVs")

    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    co = xatlas.ChartOptions()
    co.max_iterations = CHART_MAX_ITERATIONS
    if max_chart_area_fraction:
        co.max_chart_area = float(area * max_chart_area_fraction)

    if padding_texels is None:  # big textures: 1 texel at half the side keeps packing as cheap as at 2048
        padding_texels = PADDING_TEXELS if texture_size <= PADDING_LARGE_ABOVE else PADDING_TEXELS_LARGE
    # xatlas leaves at least 2 * padding (+1) of its texels between charts. Pick the packed atlas side S so
    # that 2 * padding texels of it are 2 * gutter_px texels of the final texture: S = padding * R / gutter.
    target_side = padding_texels * texture_size / float(gutter_px)

    def pack_options(resolution, padding=padding_texels):
        po = xatlas.PackOptions()
        po.resolution = max(int(round(resolution)), 16)
        po.padding = int(padding)
        po.bilinear = False  # our gutter fill replaces xatlas's bilinear border
        po.rotate_charts = bool(rotate_charts)
        return po

    # xatlas works in float32; centre the mesh so large offsets do not cost precision
    centred = (verts - verts.mean(axis=0)).astype(np.float32)
    parts = _split_faces(tri.mean(axis=1), max_part_faces)
    tick = (lambda f: progress(f, "Unwrapping UVs")) if progress is not None else (lambda f: None)
    vmapping, out_idx, uvs = _chart_parts(xatlas, centred, faces, parts, co, lambda done: tick(0.8 * done))
    resolution = target_side / _PACK_OVERSHOOT

    # pack (and repack: the charts are kept, only packing reruns, ~0.07 s a call) until the side is just right
    def repack(resolution, padding):
        re = xatlas.Atlas()
        re.add_uv_mesh(uvs.astype(np.float32), out_idx.astype(np.uint32))
        re.generate(xatlas.ChartOptions(), pack_options(resolution, padding))
        return re

    def take(re):
        vm2, idx2, uv2 = re.get_mesh(0)
        return (vmapping[vm2.astype(np.int64)], idx2.astype(np.int64), uv2.astype(np.float64) * (re.width, re.height),
                max(re.width, re.height), float(re.utilization) * re.width * re.height)

    tick(0.8)
    atlas = repack(resolution, padding_texels)
    vmapping, out_idx, uvs, side, utilization = take(atlas)

    def better(new_side, old_side):  # prefer sides that fit the target, the larger the better
        if new_side <= target_side:
            return old_side > target_side or new_side > old_side
        return old_side > target_side and new_side < old_side

    tried_res, tried_side = resolution, side
    side_res = resolution  # the packing resolution that gave the accepted side
    for _ in range(REPACK_TRIES):
        if atlas.atlas_count == 1 and SIDE_FROM * target_side <= side <= target_side:
            break
        # the side grows about linearly with the requested resolution: aim from the last attempt
        tried_res *= (AIM_SHRINK if tried_side > target_side else AIM_GROW) * target_side / tried_side
        tick(0.85)
        re = repack(tried_res, padding_texels)
        tried_side = max(re.width, re.height)
        if re.atlas_count == 1 and better(tried_side, side):
            vmapping, out_idx, uvs, side, utilization = take(re)
            atlas, side_res = re, tried_res
    for _ in range(PADDING_TRIES):  # still too big: more padding at the same packing resolution until the gap is enough
        if side <= padding_texels * texture_size / float(gutter_px):
            break
        padding_texels += 1
        tick(0.88)
        atlas = repack(side_res, padding_texels)
        vmapping, out_idx, uvs, side, utilization = take(atlas)
    if atlas.atlas_count != 1:
        raise InputError("The UV atlas did not fit in one texture; try a larger texture size.")
    tick(0.9)

    # the longer side of the packed atlas spans [0, 1] (square texels)
    uvs = uvs / float(side)
    if out_idx.shape != faces.shape:
        raise InputError("The UV unwrapper changed the number of faces; the mesh may be damaged.")
    out_idx = match_faces(faces, vmapping, out_idx)
    loop_uvs = uvs[out_idx].astype(np.float32)
    charts = _chart_components(len(faces), out_idx)
    util = utilization / float(side * side)
    result = UVAtlas(loop_uvs=loop_uvs, chart_of_face=charts, chart_count=int(charts.max()) + 1,
                     utilization=util, atlas_size=(int(atlas.width), int(atlas.height)),
                     texture_size=int(texture_size), chart_separation_px=2 * padding_texels * texture_size / side,
                     seconds=time.perf_counter() - t0)
    if progress is not None:
        progress(1.0, "Unwrapped UVs")
    return result

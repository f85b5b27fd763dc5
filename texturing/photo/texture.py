"""Built-in path, step 3: colour the clothed surface from the photo — where the photo shows it, the photo's colour
(its face aligned, its highlights and hard shadows damped); elsewhere a fill built from the same garment region's
seen colours — as per-vertex colours and as per-texel samplers for ``texturing.bake``.

The jobs, one module each:
- ``texture_parts``: which body part (garment region) each vertex belongs to, and each part's axis;
- ``texture_visibility``: whether the photo shows a surface point (front-most in the photo camera's z-buffer of the
  whole posed character, away from occlusion edges between parts that do not touch on the body, inside the person
  mask, not background);
- ``texture_face``: the map that puts the photo's eyes, nose and mouth on the head's own;
- ``texture_light``: highlights and hard shadows damped in the sampled colours;
- ``texture_fill``: the unseen colours, per part and height, from the part's seen sides (no mirrored front).

``texture_surface(verts, faces, photo_rgb, mask, camera, parts=…, axes=…, body=…, face=…)`` works on any mesh in the
photo pose (camera frame) with a part per vertex; ``texture_fitted_surface`` derives those inputs from the built-in
fit. The result, a :class:`SurfaceTexture`, has
- ``vertex_colors`` (V×3 sRGB in [0, 1]): seen colour blended with the fill by the confidence;
- ``sampler(positions, normals, face_index) -> (N, 3)``: a complete per-point colour for points on the textured
  surface in the photo pose (the fill looked up from the nearest vertices facing the same way);
- ``photo_sampler(positions, normals, face_index) -> (N, 4)``: the photo's colour and its confidence (0 where the
  photo does not show the point), for ``texturing.bake.bake_sampler(..., under=vertex colours)``: the bake puts it
  over the character's own vertex colours, which decimation carried over in the rest pose, where the parts are
  apart — so a hidden texel is always filled from its own part, never from a limb that touched it in the photo.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from ...geometry.camera import project
from ...inference.photo import face_mesh
from . import face as texture_face, fill as texture_fill, parts as texture_parts
from .light import LightDamping
from .texels import TexelFill
from .visibility import Visibility
from ...geometry.mesh import vertex_normals
from ...geometry.image import nearest, sample_pixels

from .tuning import (BG_LIKE, BG_OUT, BG_SEARCH_PX, FACE_DEPTH_TOL, HAIR_DOWN, HAIR_REACH, HAIR_ROWS, HEAD_COLUMNS,
                     HEAD_MIN_PX, INSIDE_FROM, INSIDE_MIN_PX, INSIDE_TO, MIN_HAIR_COLUMNS, MIN_HAIR_SAMPLES,
                     NORMAL_AGREE, OUTLINE_REACH, SAMPLER_NEIGHBOURS)


@dataclass
class SurfaceTexture:
    vertex_colors: np.ndarray      # (V, 3) sRGB in [0, 1]
    seen: np.ndarray               # (V,) bool: coloured from the photo
    numbers: dict = field(default_factory=dict)
    fill: np.ndarray = None        # (V, 3) the fill colours (seen vertices: their photo colour)
    parts: np.ndarray = None       # (V,) part of each vertex (texture_parts.PARTS)
    axes: np.ndarray = None        # (P, 2, 3) each part's axis (texture_parts.part_axes)
    _verts: np.ndarray = None
    _normals: np.ndarray = None
    _vis: Visibility = None
    _photo: np.ndarray = None
    _warp: object = None
    _light: object = None
    _tree: object = None
    _texels: TexelFill = None

    def texel_fill(self, character, decimated):
        """For the bake (``texturing.texture_character``): the colours under the photo per texel of ``decimated``
        (a decimated copy of ``character``, whose vertices are this surface's), the fill's steps sharp between
        vertices (``texture_texels``); None where the character is not this surface."""
        if self._texels is None or len(character.rest_verts) != len(self._texels.parts):
            return None
        return self._texels.on(character.rest_verts, character.faces, decimated.rest_verts, decimated.faces,
                               decimated.vertex_colors)

    @property
    def bake_sampler(self):
        """The sampler for ``texturing.texture_character``: the photo's colour and confidence (``photo_sampler``)
        over the fill per texel (``texel_fill``)."""
        return _BakeSampler(self)

    def photo_colours(self, points, uv):
        """The photo's colours for surface points ``points`` (N, 3, camera frame) projecting to ``uv`` (N, 2): the
        face map applied on the head, highlights and shadows damped."""
        on_head = self._vis.owner_at(uv) == texture_parts.HEAD
        src = self._warp(points, uv, on_head)
        moved = np.any(src != uv, axis=1)
        if moved.any():   # a warped sample must still land on the person
            inside = self._vis.in_mask(src[moved])
            src[np.nonzero(moved)[0][~inside]] = uv[moved][~inside]
        return self._light.damp(sample_pixels(self._photo, src), src, on_head)

    def with_image(self, image):
        """The same visibility and face map over another image of the photo's size (a matte, a coordinate image):
        its samplers sample ``image`` (H×W×C floats) as they would the photo, with no light damping."""
        return replace(self, _photo=np.asarray(image), _light=LightDamping(None, None, 0.0),
                       _tree=None)

    def photo_sampler(self, positions, normals, face_index=None):
        """(N, 4): sRGB photo colour and its confidence for surface points in the photo-pose camera frame (see the
        module docstring); the colour is 0 where the confidence is 0."""
        positions = np.asarray(positions, dtype=np.float64)
        uv, conf = self._vis.confidence(positions, np.asarray(normals, dtype=np.float64))
        out = np.zeros((len(positions), 4))
        sel = conf > 0
        if sel.any():
            out[sel, :3] = self.photo_colours(positions[sel], uv[sel])
        out[:, 3] = conf
        return out

    def sampler(self, positions, normals, face_index=None):
        """(N, 3) sRGB colours for points on the textured surface in the photo pose: the photo where seen, blended
        with the fill of the nearest vertices that face the same way."""
        positions = np.asarray(positions, dtype=np.float64)
        normals = np.asarray(normals, dtype=np.float64)
        if self._tree is None:
            from scipy.spatial import cKDTree
            self._tree = cKDTree(self._verts)
        d, idx = self._tree.query(positions, k=SAMPLER_NEIGHBOURS)
        agree = np.einsum("nc,nkc->nk", normals, self._normals[idx]) > NORMAL_AGREE
        agree[:, 0] |= ~agree.any(axis=1)
        w = agree / np.maximum(d, 1e-6)
        w /= w.sum(axis=1, keepdims=True)
        fill = np.einsum("nk,nkc->nc", w, self.fill[idx])
        pc = self.photo_sampler(positions, normals)
        c = pc[:, 3:]
        return np.clip(c * pc[:, :3] + (1 - c) * fill, 0.0, 1.0)


class _BakeSampler:
    def __init__(self, texture):
        self.texture = texture

    def __call__(self, positions, normals, face_index=None):
        return self.texture.photo_sampler(positions, normals, face_index)

    def under(self, character, decimated):
        return self.texture.texel_fill(character, decimated)


def texture_surface(verts, faces, photo_rgb, mask, camera, parts=None, axes=None, body=None, face=None,
                    rest=None, rest_axes=None, progress=None):
    """Colour ``verts`` (photo pose, camera frame) from ``photo_rgb`` (H×W×3 float sRGB in [0, 1]).

    ``parts`` (V,) part per vertex (``texture_parts.PARTS``; default: all torso); ``axes`` (P, 2, 3) each part's
    axis (``texture_parts.part_axes``; default: the mesh's vertical extent); ``body``: (verts, faces, parts) of the
    bare fitted body in the same frame, for the occlusion edges of limbs the surface may have swallowed;
    ``face``: a ``texture_face.FaceLandmarks`` for the face alignment (None: no alignment); ``rest`` (V, 3) and
    ``rest_axes`` (P, 2, 3): the vertices and part axes in a rest pose (the fill's heights are measured there, where
    a waistband or a hem is level; None: in the photo pose).
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    photo = np.asarray(photo_rgb)[..., :3]          # float32 stays float32 (a 25-megapixel photo is 300 MB)
    mask = np.asarray(mask, dtype=bool)
    n = len(verts)
    parts = np.full(n, texture_parts.TORSO) if parts is None else np.asarray(parts, dtype=np.int64)
    if axes is None:
        lo, hi = verts.min(0), verts.max(0)
        axes = np.tile(np.array([[0.5 * (lo[0] + hi[0]), lo[1], 0.5 * (lo[2] + hi[2])],
                                 [0.5 * (lo[0] + hi[0]), hi[1], 0.5 * (lo[2] + hi[2])]]), (len(texture_parts.PARTS),
                                                                                            1, 1))
    if progress is not None:
        progress(0.0, "Texturing from the photo")
    vis = Visibility(verts, faces, parts, mask, camera, photo, body)
    normals = vertex_normals(verts, faces)

    def visible(points):   # the head's facial points the z-buffer shows
        uv, z = project(points, camera)
        zb, inside = nearest(vis.zbuf, uv * vis.s)
        return inside & (z <= zb + FACE_DEPTH_TOL)
    warp = texture_face.FaceWarp(face, camera, visible)
    tex = SurfaceTexture(vertex_colors=None, seen=None, parts=parts, axes=axes, _verts=verts, _normals=normals, _vis=vis,
                         _photo=photo, _warp=warp, _light=LightDamping(photo, mask, vis.height_px))
    uv, conf = vis.confidence(verts, normals)
    seen = conf > 0
    colours = np.zeros((n, 3))
    if seen.any():
        colours[seen] = tex.photo_colours(verts[seen], uv[seen])
    if progress is not None:
        progress(0.5, "Filling the back and hidden parts")
    levels = {}
    heights = None
    if rest is not None:   # heights along the parts' axes in the rest pose, where a waistband is level
        heights, _, _ = texture_parts.part_coordinates(rest, parts, rest_axes)
        arms = [texture_parts.PART_INDEX["upperarm.L"], texture_parts.PART_INDEX["upperarm.R"]]
        levels["shoulders"] = float(texture_parts.part_coordinates(rest_axes[arms, 0], np.full(2, texture_parts.TORSO),
                                                                   rest_axes)[0].mean())
        legs = [texture_parts.PART_INDEX["upperleg.L"], texture_parts.PART_INDEX["upperleg.R"]]
        levels["hips"] = float(texture_parts.part_coordinates(rest_axes[legs, 0], np.full(2, texture_parts.TORSO),
                                                              rest_axes)[0].mean())
    if face is not None:   # the mouth's level on the head's axis (the head is rigid: same in both poses)
        mouth = np.asarray(face.mouth, dtype=bool)
        if mouth.any():
            s, _, _ = texture_parts.part_coordinates(face.head_points[mouth], np.full(int(mouth.sum()),
                                                                                   texture_parts.HEAD), axes)
            levels["mouth"] = float(s.mean())
    fill, (_, bands, heights, shade, plain) = texture_fill.fill_colours(
        verts, faces, parts, axes, colours, conf, normals, heights, levels, hair=top_of_head_colour(vis, photo, mask),
        head_outline=lambda s: head_outline_colours(vis, photo, mask, axes, s))
    c = conf[:, None]
    tex.vertex_colors = np.clip(c * colours + (1 - c) * fill, 0.0, 1.0)
    tex._texels = TexelFill(parts, heights, shade, tex.vertex_colors, bands, plain)
    tex.seen = seen
    tex.fill = fill
    tex.numbers = {"seen_fraction": float(seen.mean()),
                   "occlusion_band_fraction": vis.band_fraction(),
                   "face_aligned": bool(warp.active), **warp.numbers}
    if progress is not None:
        progress(1.0, "Texturing from the photo")
    return tex


def top_of_head_colour(vis, photo, mask):
    """The photo's colour along the top of the head's outline: in each photo column over the middle of the fitted
    head, the person pixels ``_inside_steps`` below the mask's top edge that do not look like the background (hair,
    or a bald scalp; a camera at chest height hardly sees the top of the head itself, only its outline). None when the
    head is not in view."""
    rows, cols = np.nonzero(vis.owner == texture_parts.HEAD)
    if len(rows) < HEAD_MIN_PX:
        return None
    r0, r1 = rows.min() / vis.s, rows.max() / vis.s
    c0, c1 = np.percentile(cols, HEAD_COLUMNS) / vis.s
    r0, r1 = int(max(r0 - HAIR_REACH * (r1 - r0), 0)), int(r0 + HAIR_DOWN * (r1 - r0))
    c0, c1 = int(c0), int(c1) + 1
    sub = mask[r0:r1, c0:c1]
    has = sub.any(axis=0)
    if has.sum() < MIN_HAIR_COLUMNS:
        return None
    first = np.argmax(sub, axis=0)[has] + r0
    cc = np.arange(c0, c1)[has]
    steps = _inside_steps(vis)
    rr = (first[:, None] + steps[None]).ravel()
    cc = np.repeat(cc, len(steps))
    px = _person_colours(photo, mask, rr, cc)
    return np.median(px, axis=0) if len(px) >= MIN_HAIR_SAMPLES else None


def _inside_steps(vis):
    """Pixel offsets inside the mask's edge at which the outline's colour is read: past the edge's blend (which
    grows with the photo: a person mask upsampled from the model's 256² is soft), ``INSIDE_FROM`` to
    ``INSIDE_TO`` of the person's height in, at least ``HAIR_ROWS`` pixels from the second."""
    a = max(INSIDE_MIN_PX, int(round(INSIDE_FROM * vis.height_px)))
    b = max(a + HAIR_ROWS, int(round(INSIDE_TO * vis.height_px)))
    return np.arange(a, b)


def _person_colours(photo, mask, rr, cc):
    """Colours of the photo pixels (rr, cc) that are inside the mask and do not look like the background
    ``BG_OUT`` pixels outside its edge, straight out from them (the outline of a loose mask takes in background; a
    soft mask's first outside pixels may still be the person)."""
    ok = (rr >= 0) & (rr < mask.shape[0]) & (cc >= 0) & (cc < mask.shape[1])
    rr, cc = rr[ok], cc[ok]
    ok = mask[rr, cc]
    rr, cc = rr[ok], cc[ok]
    px = photo[rr, cc]
    if not len(px):
        return px
    r0, c0 = max(rr.min() - BG_SEARCH_PX, 0), max(cc.min() - BG_SEARCH_PX, 0)
    sub = mask[r0:rr.max() + BG_SEARCH_PX + 1, c0:cc.max() + BG_SEARCH_PX + 1]
    if (~sub).any():
        from scipy.ndimage import distance_transform_edt
        _, (ri, ci) = distance_transform_edt(sub, return_indices=True)
        orr, occ = ri[rr - r0, cc - c0] + r0, ci[rr - r0, cc - c0] + c0
        d = np.stack([orr - rr, occ - cc], 1).astype(np.float64)
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        br = np.clip(np.round(orr + BG_OUT * d[:, 0]).astype(np.int64), 0, mask.shape[0] - 1)
        bc = np.clip(np.round(occ + BG_OUT * d[:, 1]).astype(np.int64), 0, mask.shape[1] - 1)
        px = px[np.linalg.norm(px - photo[br, bc], axis=1) >= BG_LIKE]
    return px


def head_outline_colours(vis, photo, mask, axes, s):
    """(B, 3) the photo's colour just inside the head's outline at the heights ``s`` (metres along the head's axis;
    NaN where the head is not at that height in the photo): on the photo row where the axis point projects, the
    person pixels ``_inside_steps`` inside the mask's edges on both sides of the fitted head's pixels (within
    ``OUTLINE_REACH`` × the head's width of them) that do not look like the background, median."""
    out = np.full((len(s), 3), np.nan)
    a, b = axes[texture_parts.HEAD]
    d = (b - a) / np.linalg.norm(b - a)
    uv, _ = project(a[None] + np.asarray(s)[:, None] * d[None], vis.camera)
    head = vis.owner == texture_parts.HEAD
    H, W = mask.shape
    cols_any = np.nonzero(head.any(axis=0))[0]
    if not len(cols_any):
        return out
    reach = OUTLINE_REACH * (cols_any[-1] - cols_any[0] + 1) / vis.s
    for k, (x, y) in enumerate(uv):          # a loop over the head's bands (a dozen), not over pixels
        r = int(y)
        rr = min(max(int(y * vis.s), 0), head.shape[0] - 1)
        c = np.nonzero(head[rr])[0]
        if not (0 <= r < H) or not len(c):
            continue
        lo, hi = c[0] / vis.s, (c[-1] + 1) / vis.s
        row = mask[r]
        samples = []
        for start, step in ((int(lo), -1), (int(hi) - 1, 1)):
            j = min(max(start, 0), W - 1)
            # walk outwards while on the person, at most ``reach``: the mask's edge beside the head
            n = 0
            while 0 <= j + step < W and row[j + step] and n < reach:
                j += step
                n += 1
            if n >= reach:
                continue
            inner = j - step * _inside_steps(vis)
            samples.append(_person_colours(photo, mask, np.full(len(inner), r), inner))
        if samples:
            px = np.concatenate(samples)
            if len(px):
                out[k] = np.median(px, axis=0)
    return out


def surface_parts(model, verts, body_verts, n_body=None):
    """(V,) part per surface vertex: the model's own (dominant bone) where the surface is the body displaced (its
    first ``n_body`` vertices; all of them when it has the body's topology), else that of the nearest body vertex
    (a garment's)."""
    body_parts = texture_parts.vertex_parts(model.weights, model.joint_names)
    n = len(body_parts) if n_body is None and len(verts) == len(body_parts) else (n_body or 0)
    if n == len(verts):
        return body_parts
    from scipy.spatial import cKDTree
    rest = body_parts[cKDTree(body_verts).query(verts[n:])[1]]
    return np.concatenate([body_parts[:n], rest])


def texture_fitted_surface(verts, faces, photo_rgb, person, fit, model, n_body=None, progress=None):
    """``texture_surface`` for the built-in path's clothed surface (photo pose, camera frame) from its fit: parts by
    the body's bones, axes from the posed joints, the bare body for occlusion edges, the face mesh's points (else
    BlazePose's face landmarks) on the head's facial features. ``n_body``: the surface's first vertices that are the
    body displaced (the rest, a garment's, follow)."""
    parts = surface_parts(model, verts, fit.verts, n_body)
    body_parts = texture_parts.vertex_parts(model.weights, model.joint_names)
    n = len(body_parts) if n_body is None else n_body
    same = n == len(body_parts)
    head = verts[:n] if same else fit.verts
    mesh = face_mesh.detect_face_mesh(photo_rgb, person.landmarks2d, person.visibility)
    face = texture_face.from_face_mesh(mesh, head) if mesh is not None else \
        texture_face.from_blazepose(person.landmarks2d, person.visibility, head)
    from ...rigging.unpose import world_rotations

    names = list(model.joint_names)
    head_up = world_rotations(fit.rotmats, model.parents)[names.index("head")] @ np.array([0.0, 1.0, 0.0]) \
        if "head" in names else None
    # the rest pose (the body's own, unposed): the body's rest vertex nearest to each surface vertex
    rest_body, rest_joints = model.shaped(fit.shape)
    from scipy.spatial import cKDTree
    rest = np.asarray(rest_body)[cKDTree(fit.verts).query(verts[n:])[1]] if n < len(verts) else np.zeros((0, 3))
    rest = np.concatenate([np.asarray(rest_body)[:n], rest]) if same else \
        np.asarray(rest_body)[cKDTree(fit.verts).query(verts)[1]]
    return texture_surface(verts, faces, photo_rgb, person.mask, fit.camera, parts=parts,
                           axes=texture_parts.part_axes(model.joint_names, fit.joints, head_up),
                           body=(fit.verts, fit.faces, body_parts), face=face, rest=rest,
                           rest_axes=texture_parts.part_axes(model.joint_names, rest_joints, (0.0, 1.0, 0.0)),
                           progress=progress)

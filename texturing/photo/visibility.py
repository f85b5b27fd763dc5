"""Which surface points the photo shows: the photo camera's z-buffer of the whole posed character, with the part
that owns every pixel, the occlusion edges between parts that do not touch on the body, the eroded person mask and
the background the mask let in.

A surface point (camera frame, with its unit normal) is *seen*, with a confidence in [0, 1], when
- it faces the camera (n·view above ``COS_SEEN``; full confidence from ``COS_FULL``),
- it is the front-most surface at its pixel: its depth is at most the z-buffer's there plus ``DEPTH_TOL`` (and the
  z-buffer's own slope over one pixel, capped at ``SLOPE_CAP``, so grazing surfaces are not lost to quantisation),
- it does not lie within ``BAND_FRAC`` of the person's height of a pixel owned by a part that is not adjacent on the
  body to the part owning its own pixel (``texture_parts.ADJACENT``) and is in front of it or close behind
  (``BEHIND``): the photo's hand on a chest or a forearm across a belly never sits exactly where the fitted character
  has it, so the chest's texels around the character's hand might be the photo's hand; they are left to the fill
  instead. Nor within ``OCCLUDER_FRAC`` of such a part where the photo there has that part's colour (nearer to its
  median than to any other part's, and that colour is not common on the part behind: a face is skin like a
  hand): the photo's hand beyond the band. The bands are bitmasks of the parts
  (computed on a coarser raster), tested against the part owning the point's pixel on the fine one. The owner map
  is taken from the textured surface and, when given, from the bare fitted body too (a surface shaped out to the
  silhouette may swallow a hand resting on the belly, which the body still has in front),
- it projects inside the person mask eroded by ``ERODE_FRAC`` of the person's height, and, within ``BG_BAND_FRAC``
  of the outline, its colour is not that of the nearest background pixel (``BG_TOL``).
"""

import numpy as np

from ...geometry.camera import project
from ...geometry.raster import rasterize
from . import parts as texture_parts
from ...geometry.image import box_downscale, nearest, resample, sample_pixels

from .tuning import (BAND_FRAC, BAND_RASTER, BEHIND, BG_BAND_FRAC, BG_TOL, COS_FULL, COS_SEEN, DEPTH_TOL, ERODE_FRAC,
                     ERODE_MIN_PX, MASK_RASTER, MAX_RASTER, OCCLUDER_FRAC, OCCLUDER_TOL, PART_COLOUR_MIN_PX,
                     SHARED_FRAC, SLOPE_CAP)



def owner_raster(verts, faces, parts, camera, H, W, scale):
    """Z-buffer (H×W, inf = empty) and the part owning each pixel (H×W, -1 = empty) of a camera-frame mesh."""
    uv, z = project(verts, camera)
    fid, bary, zbuf = rasterize(uv * scale, z, faces, H, W)
    owner = np.full((H, W), -1, np.int64)
    cov = fid >= 0
    if cov.any():
        corner = np.asarray(faces)[fid[cov], np.argmax(bary[cov], axis=1)]
        owner[cov] = np.asarray(parts)[corner]
    return zbuf, owner


def _near_parts(zbuf, owner, radius_px):
    """For every part h present: its index, a box, and the box's pixels within ``radius_px`` of h's pixels where h is
    in front or at most ``BEHIND`` behind (each part filtered over its own box grown by the radius only)."""
    from scipy.ndimage import minimum_filter

    r = int(np.ceil(radius_px))
    H, W = owner.shape
    for h in np.unique(owner):
        if h < 0 or r < 1:
            continue
        rows = np.nonzero((owner == h).any(axis=1))[0]
        cols = np.nonzero((owner == h).any(axis=0))[0]
        y0, y1 = max(rows[0] - r, 0), min(rows[-1] + r + 1, H)
        x0, x1 = max(cols[0] - r, 0), min(cols[-1] + r + 1, W)
        o, z = owner[y0:y1, x0:x1], zbuf[y0:y1, x0:x1]
        d = np.where(o == h, z, np.inf).astype(np.float32)
        near = minimum_filter(d, size=2 * r + 1, mode="constant", cval=np.inf) < np.where(o >= 0, z, np.inf) + BEHIND
        yield int(h), (slice(y0, y1), slice(x0, x1)), near


def occlusion_band(zbuf, owner, radius_px):
    """H×W bitmask (bit h = part h): the parts within ``radius_px`` of each pixel that are in front of it or at most
    ``BEHIND`` behind. A surface point at that pixel is in an occlusion band when one of them is not adjacent to its
    own part (``incompatible_bits``)."""
    bits = np.zeros(owner.shape, np.int32)
    for h, box, near in _near_parts(zbuf, owner, radius_px):
        bits[box] |= near.astype(np.int32) << h
    return bits


def occluder_coloured(photo, zbuf, owner, radius_px, part_colours):
    """H×W bitmask like ``occlusion_band``: part h where the pixel is within ``radius_px`` of h, within
    ``OCCLUDER_TOL`` of h's median colour, and nearer to it than to any other part's: the photo's hand a little
    beyond the character's hand. Not on a part that itself shows h's colour over ``SHARED_FRAC`` of its pixels
    (a face beside a hand is skin too: the colour cannot tell them apart there)."""
    bits = np.zeros(owner.shape, np.int32)
    keys = list(part_colours)
    if len(keys) < 2:
        return bits
    refs = np.stack([part_colours[k] for k in keys])
    present = owner >= 0
    counts = np.bincount(owner[present], minlength=int(owner.max()) + 1)
    for h, box, near in _near_parts(zbuf, owner, radius_px):
        if h not in part_colours:
            continue
        like = np.linalg.norm(photo[present] - part_colours[h], axis=-1) < OCCLUDER_TOL
        shared = np.bincount(owner[present], weights=like, minlength=len(counts)) / np.maximum(counts, 1)
        shared[h] = 0.0
        d = np.linalg.norm(photo[box][..., None, :] - refs, axis=-1)
        mine = d[..., keys.index(h)]
        others = np.delete(d, keys.index(h), axis=-1).min(axis=-1)
        distinct = shared[np.maximum(owner[box], 0)] < SHARED_FRAC
        bits[box] |= (near & (mine < OCCLUDER_TOL) & (mine < others) & distinct).astype(np.int32) << h
    return bits


def incompatible_bits():
    """(P,) for each part the bitmask of the parts that are not adjacent to it on the body."""
    ok = texture_parts.compatible()
    return np.array([sum(1 << h for h in range(len(ok)) if not ok[p, h]) for p in range(len(ok))], np.int32)


def part_colours(photo, owner, min_pixels=PART_COLOUR_MIN_PX):
    """Median photo colour of the pixels each part owns (parts with at least ``min_pixels``)."""
    out = {}
    for p in np.unique(owner):
        sel = owner == p
        if p >= 0 and sel.sum() >= min_pixels:
            out[int(p)] = np.median(photo[sel], axis=0)
    return out



class Visibility:
    """The photo camera's view of the posed character (see the module docstring); ``confidence`` tests points."""

    def __init__(self, verts, faces, parts, mask, camera, photo=None, body=None):
        from scipy.ndimage import distance_transform_edt

        Hp, Wp = mask.shape
        s = min(1.0, MAX_RASTER / max(Hp, Wp))
        self.s = s
        self.H, self.W = max(1, int(round(Hp * s))), max(1, int(round(Wp * s)))
        self.camera = camera
        zbuf, owner = owner_raster(verts, faces, parts, camera, self.H, self.W, s)
        self.zbuf, self.owner = zbuf, owner
        # slope of the depth over one pixel (capped): grazing surfaces keep their texels
        gy, gx = np.gradient(np.where(np.isfinite(zbuf), zbuf, np.nan))
        slope = np.nan_to_num(np.hypot(gx, gy), nan=SLOPE_CAP)
        self.tol = (DEPTH_TOL + np.minimum(slope, SLOPE_CAP)).astype(np.float32)
        rows = np.nonzero(mask.any(axis=1))[0]
        hpx = float(rows[-1] - rows[0] + 1) if len(rows) else float(Hp)
        self.height_px = hpx
        # occlusion bands on a raster of at most BAND_RASTER (they are many pixels wide)
        sb = min(1.0, BAND_RASTER / max(Hp, Wp))
        Hb, Wb = max(1, int(round(Hp * sb))), max(1, int(round(Wp * sb)))
        self.sb = sb
        rasters = [owner_raster(verts, faces, parts, camera, Hb, Wb, sb)]
        if body is not None:
            rasters.append(owner_raster(body[0], body[1], body[2], camera, Hb, Wb, sb))
        self.band = np.zeros((Hb, Wb), np.int32)
        for zb, ob in rasters:
            self.band |= occlusion_band(zb, ob, BAND_FRAC * hpx * sb)
        if photo is not None:
            small = resample(photo, Hb, Wb)
            colours = part_colours(small, rasters[0][1])
            for zb, ob in rasters:
                self.band |= occluder_coloured(small, zb, ob, OCCLUDER_FRAC * hpx * sb, colours)
        self.incompatible = incompatible_bits()
        # the mask's maps on a raster of at most MASK_RASTER (a 25-megapixel photo's mask is never distance-
        # transformed at full size): the eroded mask, the distance to the outline, the nearest background colour

        fm = max(1, int(np.ceil(max(Hp, Wp) / MASK_RASTER)))      # an integer factor: box filters, no resampling
        sm = 1.0 / fm
        self.sm = sm
        m = mask if fm == 1 else box_downscale(mask.astype(np.float32), fm) >= 0.5
        k = max(ERODE_MIN_PX, int(round(ERODE_FRAC * hpx)))
        self.photo = photo
        self.bg_band = BG_BAND_FRAC * hpx
        self.edge_dist = None
        if m.any() and (~m).any():
            dist, (ri, ci) = distance_transform_edt(m, return_indices=True)
            self.mask = dist > k * sm
            if photo is not None:
                self.edge_dist = (dist / sm).astype(np.float32)
                small = photo if fm == 1 else box_downscale(photo, fm)
                self.bg_colour = small[ri, ci].astype(np.float32)
        else:
            self.mask = m
        if not self.mask.any():
            self.mask = m

    def in_mask(self, uv):
        """Whether the photo pixels ``uv`` (N, 2) lie inside the eroded person mask."""
        inside, ok = nearest(self.mask, np.asarray(uv) * self.sm)
        return inside & ok

    def band_fraction(self):
        """Share of the character's pixels in some occlusion band (for the numbers)."""
        cover = self.owner >= 0
        if not cover.any():
            return 0.0
        r, c = np.nonzero(cover)
        bits = self.band[np.minimum((r * self.sb / self.s).astype(np.int64), self.band.shape[0] - 1),
                         np.minimum((c * self.sb / self.s).astype(np.int64), self.band.shape[1] - 1)]
        return float(np.mean((bits & self.incompatible[self.owner[r, c]]) != 0))

    def owner_at(self, uv):
        """Part owning the photo pixels ``uv`` (N, 2) in the z-buffer (-1: none)."""
        o, inside = nearest(self.owner, uv * self.s)
        return np.where(inside, o, -1)

    def confidence(self, points, normals):
        """(uv photo px, confidence in [0, 1]) of camera-frame points with unit normals."""
        uv, z = project(points, self.camera)
        view = -points / np.maximum(np.linalg.norm(points, axis=1, keepdims=True), 1e-12)
        cosv = np.einsum("nc,nc->n", normals, view)
        conf = np.clip((cosv - COS_SEEN) / (COS_FULL - COS_SEEN), 0.0, 1.0)
        cand = np.nonzero(conf > 0)[0]
        xy = uv[cand] * self.s
        zb, inside = nearest(self.zbuf, xy)
        tol, _ = nearest(self.tol, xy)
        bits, _ = nearest(self.band, uv[cand] * self.sb)
        own, _ = nearest(self.owner, xy)
        band = (bits & self.incompatible[np.maximum(own, 0)]) != 0
        in_mask, inside2 = nearest(self.mask, uv[cand] * self.sm)
        ok = inside & inside2 & in_mask & ~band & (z[cand] <= zb + tol)
        conf[cand[~ok]] = 0.0
        if self.edge_dist is not None:
            cand = cand[ok]
            d, _ = nearest(self.edge_dist, uv[cand] * self.sm)
            near = cand[d < self.bg_band]
            if len(near):
                bgc, _ = nearest(self.bg_colour, uv[near] * self.sm)
                col = sample_pixels(self.photo, uv[near])
                like_bg = np.linalg.norm(col - bgc, axis=1) < BG_TOL
                conf[near[like_bg]] = 0.0
        return uv, conf

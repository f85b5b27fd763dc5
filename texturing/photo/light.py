"""The photo's light taken out of the colours before they are baked: specular highlights and hard shadows damped, so
a character that Blender lights again is not lit twice (white patches on dark trousers, a black shadow under an arm).

Reference: the local median colour of the person (per linear channel), over a square of ``REF_FRAC`` of the person's
height, computed on a small copy of the person's box (at most ``REF_SIDE`` pixels) with the background replaced by
the nearest person pixel, so the outline does not drag it down. A colour's luminance ratio r to that reference says
how much brighter or darker than its surroundings it is:
- above ``HI`` it is taken for a highlight: light reflected off the surface is white (the dichromatic model), so the
  excess is *subtracted* in equal parts from the three linear channels (as far as the darkest allows; the rest
  scaled), bringing back the diffuse colour's saturation; ``HI_KEEP`` of the excess above ``HI`` is kept;
- below ``LO``, with the surroundings' own hue (log channel ratios within ``SHADOW_HUE_TOL``: a black belt on a
  blue shirt, lips or eyes have their own), it is taken for a hard shadow: shading multiplies the albedo, so the
  colour is *scaled* up: r becomes r^e, e going from 1 at ``LO`` to ``SHADOW_EXP`` at ``LO_FULL`` and below
  (continuous, so a penumbra shows no step), by at most ``MAX_GAIN``. Never on the head, whose dark features (eyes,
  brows, nostrils) share the skin's hue.
Both only as patches, where less than ``MAX_PATCH`` of the reference's square is as much brighter (darker): a white
shirt beside dark trousers, or the trousers beside it, is a region of its own and stays. A highlight also only where
the brightness changes softly around it (``MAX_STEEPNESS``): a white print, text or a button has sharp edges and
stays. Everything else (the garment's own pattern, soft shading) is untouched. The corrections are a pointwise
function of the sampled colour and the reference at its pixel, applied as colours are sampled (no full-size copy of
a large photo is made).
"""

import numpy as np

from ...geometry.image import box_downscale, sample_pixels
from ...geometry.colour import linear_to_srgb, srgb_to_linear

from .tuning import (HI, HI_KEEP, LO, LO_FULL, MAX_GAIN, MAX_PATCH, MAX_STEEPNESS, REF_COARSE, REF_COARSE_MIN_WINDOW,
                     REF_FRAC, REF_SIDE, SHADOW_EXP, SHADOW_HUE_TOL, SHADOW_LOG_FLOOR, STEEP_WINDOW_DIV)

_LUMA = np.array([0.2126, 0.7152, 0.0722])


class LightDamping:
    """Local luminance reference of the person in a photo, and ``damp(colours, uv)`` (see the module docstring)."""

    def __init__(self, photo, mask, height_px):
        from scipy.ndimage import distance_transform_edt, median_filter


        self.active = photo is not None and bool(mask.any())
        if not self.active:
            return
        rows = np.nonzero(mask.any(axis=1))[0]
        cols = np.nonzero(mask.any(axis=0))[0]
        y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        f = max(1, int(np.ceil(max(y1 - y0, x1 - x0) / REF_SIDE)))
        small = np.log(np.maximum(srgb_to_linear(box_downscale(np.asarray(photo[y0:y1, x0:x1, :3]), f)), 1e-4))
        m = box_downscale(mask[y0:y1, x0:x1].astype(np.float32), f) > 0.5
        if not m.any():
            self.active = False
            return
        if (~m).any():
            _, (ri, ci) = distance_transform_edt(~m, return_indices=True)
            small = small[ri, ci]
        from scipy.ndimage import uniform_filter, zoom

        size = max(3, int(round(REF_FRAC * height_px / f)) | 1)
        # the median on a copy REF_COARSE times smaller again (it is smooth at this scale), brought back bilinearly
        g = max(1, min(REF_COARSE, size // REF_COARSE_MIN_WINDOW))
        coarse = box_downscale(small, g) if g > 1 else small
        cs = max(3, int(round(size / g)) | 1)
        med = np.stack([median_filter(coarse[..., c], size=cs, mode="nearest") for c in range(3)], -1)
        if g > 1:
            med = zoom(med, (small.shape[0] / med.shape[0], small.shape[1] / med.shape[1], 1), order=1,
                       mode="nearest", grid_mode=True)
        self.ref = med
        # how much of each pixel's surroundings is as much brighter / darker: a highlight or a shadow is a patch,
        # a white shirt beside dark trousers (or the trousers beside the shirt) is a region
        ratio = (np.exp(small) @ _LUMA) / np.maximum(np.exp(self.ref) @ _LUMA, 1e-6)
        self.bright = uniform_filter((ratio > HI).astype(np.float32), size=size, mode="nearest")[..., None]
        # a highlight fades out softly; a print's or a button's edge is sharp: the steepest change of the luminance
        # nearby against the brightest luminance nearby, per person height
        from scipy.ndimage import maximum_filter
        Y = np.exp(small) @ _LUMA
        gy, gx = np.gradient(Y)
        k = max(3, size // STEEP_WINDOW_DIV) | 1
        steep = maximum_filter(np.hypot(gx, gy), size=k, mode="nearest") / np.maximum(
            maximum_filter(Y, size=k, mode="nearest"), 1e-6) * height_px / f
        self.sharp = steep[..., None].astype(np.float32)
        self.dark = uniform_filter((ratio < LO).astype(np.float32), size=size, mode="nearest")[..., None]
        self.origin = np.array([x0, y0], dtype=np.float64)
        self.f = f

    def damp(self, colours, uv, on_head=None):
        """``colours`` (N, 3 sRGB, sampled at photo pixels ``uv`` N×2) with highlights and hard shadows damped;
        ``on_head`` (N,) bool: points of the head, whose dark features (eyes, brows, lips) are never shadows."""
        if not self.active or not len(colours):
            return colours
        lin = srgb_to_linear(colours)
        Y = np.maximum(lin @ _LUMA, 1e-6)
        q = (np.asarray(uv) - self.origin) / self.f
        ref_lin = np.exp(sample_pixels(self.ref, q))
        ref = np.maximum(ref_lin @ _LUMA, 1e-6)
        r = Y / ref
        out = lin.copy()
        hi = (r > HI) & (sample_pixels(self.bright, q)[:, 0] < MAX_PATCH) & (sample_pixels(self.sharp, q)[:, 0] <
                                                                             MAX_STEEPNESS)
        if hi.any():
            target = ref[hi] * (HI + (r[hi] - HI) * HI_KEEP)
            excess = Y[hi] - target
            grey = np.minimum(excess, lin[hi].min(axis=1))             # white light removed, as far as it goes
            rest = np.maximum(lin[hi] - grey[:, None], 0.0)
            Yr = np.maximum(rest @ _LUMA, 1e-6)
            out[hi] = rest * np.minimum(1.0, target / Yr)[:, None]
        # a shadow darkens the surroundings' own colour: same hue, much less light (a dark feature has its own hue)
        d = np.log(lin + SHADOW_LOG_FLOOR) - np.log(ref_lin + SHADOW_LOG_FLOOR)
        hue = np.abs(d - d.mean(axis=1, keepdims=True)).max(axis=1)
        lo = (r < LO) & (hue < SHADOW_HUE_TOL) & (sample_pixels(self.dark, q)[:, 0] < MAX_PATCH)
        if on_head is not None:
            lo &= ~np.asarray(on_head, dtype=bool)
        if lo.any():
            t = np.clip((LO - r[lo]) / (LO - LO_FULL), 0.0, 1.0)
            lifted = r[lo] ** (1.0 - t * (1.0 - SHADOW_EXP))        # continuous at LO, fully compressed below
            out[lo] = lin[lo] * np.minimum(lifted / r[lo], MAX_GAIN)[:, None]
        return linear_to_srgb(np.clip(out, 0.0, 1.0))

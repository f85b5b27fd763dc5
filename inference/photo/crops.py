"""Square crops in and out of a photo of any size: the box-filtered downscale, the bilinear crop BlazePose
runs on, and the crop's segmentation logits pasted back as a full-resolution mask, band by band so a large
photo never gets a full-size float copy."""

import numpy as np

from ...geometry.image import box_downscale
from . import blazepose as bp
from .tuning import MASK_BAND_ROWS, PASTE_GRID_FACTOR



def _axis_weights(q, n):
    """Bilinear taps along one axis at index coordinates q in an axis of length n (zero outside)."""
    j0 = np.floor(q).astype(np.int64)
    t = (q - j0).astype(np.float32)
    j1 = j0 + 1
    w0 = (1.0 - t) * ((j0 >= 0) & (j0 < n))
    w1 = t * ((j1 >= 0) & (j1 < n))
    return np.clip(j0, 0, max(n - 1, 0)), np.clip(j1, 0, max(n - 1, 0)), w0.astype(np.float32), w1.astype(np.float32)


def sample_square(img, cx, cy, side, out=bp.INPUT_SIZE):
    """The out×out crop of the square (centre cx, cy; side) of img, zero outside the image.

    Coordinates are continuous (pixel j spans [j, j+1)). Large squares are box-prefiltered by an
    integer factor before the bilinear resample, so a big photo is not aliased."""
    H, W = img.shape[:2]
    x0, y0 = cx - side / 2.0, cy - side / 2.0
    rx0, ry0 = max(int(np.floor(x0)) - 1, 0), max(int(np.floor(y0)) - 1, 0)
    rx1, ry1 = min(int(np.ceil(x0 + side)) + 1, W), min(int(np.ceil(y0 + side)) + 1, H)
    crop = np.zeros((out, out) + img.shape[2:], np.float32)
    if rx1 <= rx0 or ry1 <= ry0:
        return crop
    k = max(1, int(side // out))  # box-prefilter so the region is out..2·out pixels
    reg = box_downscale(img[ry0:ry1, rx0:rx1], k)
    if reg.shape[0] == 0 or reg.shape[1] == 0:
        return crop
    centres = (np.arange(out, dtype=np.float64) + 0.5) * (side / out)
    qy = (y0 + centres - ry0) / k - 0.5
    qx = (x0 + centres - rx0) / k - 0.5
    yj0, yj1, wy0, wy1 = _axis_weights(qy, reg.shape[0])
    xj0, xj1, wx0, wx1 = _axis_weights(qx, reg.shape[1])
    ext = (slice(None),) + (None,) * (reg.ndim - 1)
    rows = reg[yj0] * wy0[ext] + reg[yj1] * wy1[ext]
    ext2 = (None, slice(None)) + (None,) * (reg.ndim - 2)
    return (rows[:, xj0] * wx0[ext2] + rows[:, xj1] * wx1[ext2]).astype(np.float32, copy=False)


def paste_logits(logits, cx, cy, side, shape, out_mask=None, band=MASK_BAND_ROWS):
    """Threshold (> 0) the crop's logit map resampled onto an image of ``shape`` (H, W): bool H×W.

    Only the pixels inside the square are computed, band by band, so memory stays bounded. When the
    square is over 4× the map's resolution, the bilinear map is evaluated on a grid of k×k photo
    pixels (k = side // 1024) and repeated: the edge moves by under k/2 pixels."""
    H, W = shape
    mask = np.zeros((H, W), bool) if out_mask is None else out_mask
    n = logits.shape[0]
    x0, y0 = cx - side / 2.0, cy - side / 2.0
    px0, py0 = max(int(np.floor(x0)), 0), max(int(np.floor(y0)), 0)
    px1, py1 = min(int(np.ceil(x0 + side)), W), min(int(np.ceil(y0 + side)), H)
    if px1 <= px0 or py1 <= py0:
        return mask
    k = max(1, int(side // (PASTE_GRID_FACTOR * n)))
    xs = np.arange(px0, px1, k)
    qx = (xs + 0.5 * k - x0) * (n / side) - 0.5
    xj0, xj1, wx0, wx1 = _axis_weights(np.clip(qx, 0, n - 1), n)
    cols = logits[:, xj0] * wx0 + logits[:, xj1] * wx1  # (n, columns)
    band = max(k, band - band % k)
    for b0 in range(py0, py1, band):
        b1 = min(b0 + band, py1)
        ys = np.arange(b0, b1, k)
        qy = (ys + 0.5 * k - y0) * (n / side) - 0.5
        yj0, yj1, wy0, wy1 = _axis_weights(np.clip(qy, 0, n - 1), n)
        vals = (cols[yj0] * wy0[:, None] + cols[yj1] * wy1[:, None]) > 0
        if k > 1:
            vals = np.repeat(np.repeat(vals, k, axis=0)[: b1 - b0], k, axis=1)[:, : px1 - px0]
        mask[b0:b1, px0:px1] = vals
    return mask

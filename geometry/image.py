"""Image sampling and resampling on numpy arrays (row 0 = top; pixel (r, c) spans [c, c+1) × [r, r+1), centre at
(c + .5, r + .5)): the one place for bilinear and nearest lookups and for shrinking photos and masks."""

import numpy as np


def sample_pixels(image, xy):
    """Bilinear lookup of an (H, W, C) image (row 0 = top) at continuous pixel coordinates ``xy`` (N, 2; pixel
    centres at +0.5), clamped to the image. Keeps the image's float precision (float32 stays float32)."""
    img = np.asarray(image)
    h, w = img.shape[:2]
    x = np.clip(np.asarray(xy[:, 0], dtype=np.float64) - 0.5, 0, w - 1)
    y = np.clip(np.asarray(xy[:, 1], dtype=np.float64) - 0.5, 0, h - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    fx = (x - x0)[:, None]
    fy = (y - y0)[:, None]
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


def sample_image(image, uv):
    """Bilinear lookup of an (H, W, C) image (row 0 = top) at UVs (N, 2); returns float (N, C) in image units."""
    h, w = np.shape(image)[:2]
    uv = np.asarray(uv, dtype=np.float64)
    return sample_pixels(np.asarray(image, dtype=np.float64), np.stack([uv[:, 0] * w, (1.0 - uv[:, 1]) * h], 1))


def nearest(img, xy):
    """Nearest-pixel lookup of ``img`` at continuous pixel coordinates ``xy`` (…, 2), clamped to the image, and
    whether each point lies inside it."""
    H, W = img.shape[:2]
    x, y = xy[..., 0], xy[..., 1]
    c = np.clip(np.floor(x).astype(np.int64), 0, W - 1)
    r = np.clip(np.floor(y).astype(np.int64), 0, H - 1)
    inside = (x >= 0) & (x < W) & (y >= 0) & (y < H)
    return img[r, c], inside


def nearest_or_zero(img, xy):
    """Nearest-pixel lookup of a 2-D array at ``xy`` (…, 2), zero (False) outside it."""
    values, inside = nearest(img, xy)
    return np.where(inside, values, np.zeros((), img.dtype))


def resample(image, H, W):
    """The image at the pixel centres of an H×W raster over the same view (bilinear)."""
    Hp, Wp = image.shape[:2]
    yy, xx = np.meshgrid((np.arange(H) + 0.5) * Hp / H, (np.arange(W) + 0.5) * Wp / W, indexing="ij")
    return sample_pixels(image, np.stack([xx.ravel(), yy.ravel()], 1)).reshape(H, W, -1)


def box_downscale(img, f):
    """Average f×f blocks (the trailing partial block is dropped); no full-size temporary. For photos, whose
    integer-factor copies must keep every pixel's weight.

    Rows are summed first (a reduction over contiguous rows, fast), then the columns of the result,
    which is only 1/f of the image."""
    if f <= 1:
        return img
    h, w = img.shape[0] // f, img.shape[1] // f
    tail = img.shape[2:]
    c = int(np.prod(tail)) if tail else 1
    out = np.empty((h, w) + tail, np.float32)
    band = max(1, (64 << 20) // max(1, img.shape[1] * c * 4 * f))  # output rows per band (~64 MB read)
    for r0 in range(0, h, band):
        r1 = min(h, r0 + band)
        rows = img[r0 * f : r1 * f, : w * f].reshape(r1 - r0, f, w * f * c).sum(axis=1, dtype=np.float32)
        out[r0:r1] = rows.reshape(r1 - r0, w, f, *tail).sum(axis=2, dtype=np.float32)
    out *= 1.0 / (f * f)
    return out


def downscale_mask(mask, H, W):
    """A boolean mask at any H×W (not only integer factors): 2×2 point samples inside each target pixel, True where
    at least half of them are."""
    mh, mw = mask.shape
    if (mh, mw) == (H, W):
        return mask.astype(bool)
    acc = np.zeros((H, W))
    for dy in (-0.25, 0.25):
        for dx in (-0.25, 0.25):
            yy = np.clip(((np.arange(H) + 0.5 + dy) * mh / H).astype(np.int64), 0, mh - 1)
            xx = np.clip(((np.arange(W) + 0.5 + dx) * mw / W).astype(np.int64), 0, mw - 1)
            acc += mask[yy][:, xx]
    return acc >= 2

"""sRGB transfer functions (IEC 61966-2-1): colours are stored and shown in sRGB, but blended in linear light."""

import numpy as np


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


_LUT_BITS = 16
_LIN_TO_SRGB8 = None


def linear_to_srgb8(lin):
    """Linear [0, 1] floats to sRGB bytes through a 65536-entry table (exact to the byte above ~1e-5)."""
    global _LIN_TO_SRGB8
    if _LIN_TO_SRGB8 is None:
        x = np.arange(1 << _LUT_BITS) / float((1 << _LUT_BITS) - 1)
        _LIN_TO_SRGB8 = np.round(linear_to_srgb(x) * 255.0).astype(np.uint8)
    scale = float((1 << _LUT_BITS) - 1)
    idx = np.clip(np.asarray(lin, dtype=np.float32) * np.float32(scale) + np.float32(0.5), 0, scale)
    return _LIN_TO_SRGB8[idx.astype(np.int32)]


def srgb_to_lab(c):
    """sRGB in [0, 1] (…×3) to CIE L*a*b* (D65): distances there track what a person sees as a colour change."""
    lin = srgb_to_linear(c)
    M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = lin @ M.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 216 / 24389, np.cbrt(xyz), (24389 / 27 * xyz + 16) / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)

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

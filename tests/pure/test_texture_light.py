"""Highlights and hard shadows damped before baking (texturing/photo/light.py), on images with known truth: a
garment of one diffuse colour with a soft white specular highlight (light added equally to the three linear
channels, as the dichromatic model has it) and a hard shadow (its colour scaled down), beside features that must
stay: a red print on a white shirt, a dark eye on a face."""

import numpy as np

from character_from_photo.texturing.photo.light import LightDamping
from character_from_photo.geometry.colour import linear_to_srgb, srgb_to_linear

H = W = 400


def _scene():
    """(photo sRGB, mask, diffuse sRGB, highlight mask, shadow mask, print mask): a dark blue garment over the frame,
    a soft highlight blob, a shadow band; a white shirt panel with a red print."""
    yy, xx = np.mgrid[0:H, 0:W] + 0.5
    diffuse = np.zeros((H, W, 3))
    diffuse[:] = (0.12, 0.14, 0.3)
    shirt = (xx > 300)
    diffuse[shirt] = (0.92, 0.92, 0.9)
    logo = shirt & (np.abs(xx - 350) < 12) & (np.abs(yy - 100) < 12)
    diffuse[logo] = (0.8, 0.1, 0.1)
    text = (np.abs(xx - 200) < 14) & (np.abs(yy - 60) < 4)          # a white print on the dark garment
    diffuse[text] = (0.95, 0.95, 0.95)
    lin = srgb_to_linear(diffuse)
    blob = np.exp(-((xx - 120) ** 2 + (yy - 120) ** 2) / (2 * 8.0 ** 2))   # a soft patch ~5 % of the height across
    lin = lin + 0.12 * blob[..., None]
    shadow = (np.abs(yy - 300) < 6) & (xx < 250)
    lin[shadow] *= 0.3
    photo = linear_to_srgb(np.clip(lin, 0, 1))
    mask = np.ones((H, W), bool)
    mask[:5], mask[-5:] = False, False
    return photo, mask, diffuse, blob > 0.3, shadow, logo | text


def _damp(photo, mask, sel, on_head=None):
    d = LightDamping(photo, mask, height_px=H)
    r, c = np.nonzero(sel)
    uv = np.stack([c + 0.5, r + 0.5], 1)
    return d.damp(photo[r, c], uv, None if on_head is None else np.full(len(uv), on_head))


def _luma(srgb):
    return srgb_to_linear(srgb) @ np.array([0.2126, 0.7152, 0.0722])


def test_a_specular_highlight_is_damped():
    """The light the highlight adds (luminance above the diffuse colour's) is at least halved."""
    photo, mask, diffuse, hi, _, _ = _scene()
    before = np.mean(_luma(photo[hi]) - _luma(diffuse[hi]))
    after = np.mean(_luma(_damp(photo, mask, hi)) - _luma(diffuse[hi]))
    print(f"highlight: excess luminance {before:.4f} -> {after:.4f}")
    assert after < 0.5 * before


def test_a_hard_shadow_is_lifted():
    """The light a hard shadow takes away (luminance below the diffuse colour's) shrinks by at least a quarter."""
    photo, mask, diffuse, _, sh, _ = _scene()
    before = np.mean(_luma(diffuse[sh]) - _luma(photo[sh]))
    after = np.mean(_luma(diffuse[sh]) - _luma(_damp(photo, mask, sh)))
    print(f"shadow: missing luminance {before:.4f} -> {after:.4f}")
    assert after < 0.75 * before


def test_features_with_their_own_colour_stay():
    """The garment away from the light, a red print on a white shirt, a white print on the dark garment, and dark
    eyes on the head are not touched."""
    photo, mask, diffuse, hi, sh, logo = _scene()
    yy, xx = np.mgrid[0:H, 0:W]
    plain = (xx < 250) & (np.abs(yy - 200) < 20)
    for what, sel in (("plain garment", plain), ("prints", logo)):
        change = np.abs(_damp(photo, mask, sel) - photo[sel]).max()
        assert change < 1e-6, f"{what} changed by {change}"
    # a dark eye in skin, on the head: never taken for a shadow
    face = photo.copy()
    face[:, :300] = linear_to_srgb(srgb_to_linear(np.array([0.85, 0.65, 0.55])))
    eye = (np.abs(xx - 150) < 6) & (np.abs(yy - 150) < 4)
    face[eye] = (0.08, 0.06, 0.05)
    assert np.abs(_damp(face, mask, eye, on_head=True) - face[eye]).max() < 1e-6

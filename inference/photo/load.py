"""Reading a user's photo into an upright sRGB array (and its mask, when the photo brings a real one).

What a photo file may hold, and what is done with it:
- EXIF orientation (phones store pictures sideways and say so): applied, so the array is what the user sees;
  ``upright_image`` gives the same upright picture to the previews and the camera background.
- 8- and 16-bit, greyscale, bilevel, palette, CMYK, RGB(A), LA: all become 8-bit-per-channel RGB. Pillow
  opens a 16-bit greyscale PNG as "I;16" and its own conversion clips it to white; it is rescaled here.
- An embedded ICC profile that is not sRGB (phones write Display P3; CMYK files carry theirs) is converted
  to sRGB with littlecms (Pillow's ImageCms), perceptual intent.
- Alpha is the person mask only when it really cuts someone out (``alpha_mask_problem``): enough of the
  frame transparent, one main opaque region, nearly binary. Otherwise it is ignored with a warning.
- ``<name>_mask.png`` beside the photo is checked the same way (``mask_file_problem``: same size, close to
  binary, neither empty nor the whole frame); a failing one is ignored with a warning that says why. Whether
  it covers the person is checked once the person is found (``person.detect_person``).
The checks here fail with a message that names the file, before any heavy work starts.
"""

import io
import os

import numpy as np

from ...errors import InputError
from .tuning import (CUTOUT_MAIN_REGION, CUTOUT_MIN_OPAQUE, CUTOUT_MIN_TRANSPARENT, GREY_HI, GREY_LO, MASK_CHECK_SIDE,
                     MASK_MAX_GREY, MAX_DECODE_PIXELS, MAX_PIXELS, MIN_SIDE, UPRIGHT_DECODE_AREA)

PHOTO_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")


class Photo:
    """An RGB photo as float32 in [0, 1] (H×W×3), with an optional person mask (H×W bool).

    A JPEG over ``MAX_DECODE_PIXELS`` is read at a reduced scale (``info["size"]`` is the file's upright size,
    ``info["read_size"]`` what was read); a mask file must match the file's size and is scaled with it.

    ``warnings``: sentences for the user (an alpha or mask file that was ignored, and why; a colour profile
    converted). ``info``: what the file was (mode, bit depth, EXIF orientation, ICC profile name).
    """

    def __init__(self, path, rgb, mask=None, mask_source=None, warnings=None, info=None):
        self.path = path
        self.rgb = rgb
        self.mask = mask
        self.mask_source = mask_source  # "alpha", "file" or None
        self.warnings = list(warnings or [])
        self.info = dict(info or {})

    @property
    def height(self):
        return self.rgb.shape[0]

    @property
    def width(self):
        return self.rgb.shape[1]


def check_photo_path(path):
    """Raise InputError unless ``path`` names a readable photo file of a supported type."""
    if not path:
        raise InputError("No photo was chosen: pick a PNG, JPEG, WebP or TIFF file.")
    name = os.path.basename(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in PHOTO_EXTENSIONS:
        raise InputError(
            f"'{name}' is not a supported photo type ({ext or 'no extension'}): "
            "use PNG, JPEG, WebP or TIFF."
        )
    if not os.path.isfile(path):
        raise InputError(f"Photo not found: {path}")
    if not os.access(path, os.R_OK):
        raise InputError(f"Photo cannot be read (permission denied): {path}")


def mask_path_for(path):
    """The ``<name>_mask.png`` that may sit beside a photo."""
    stem, _ = os.path.splitext(path)
    return stem + "_mask.png"


# ------------------------------------------------------------------------------------------ decoding


def _open_image(path, max_pixels=None):
    """(decoded image with EXIF orientation applied, that orientation (1 = as stored), the upright full size).

    A JPEG over ``max_pixels`` is decoded at 1/2, 1/4 or 1/8 scale by the JPEG decoder itself (DCT scaling: a
    proper downsample, and 4× less work per halving); other formats are decoded whole."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    name = os.path.basename(path)
    try:
        img = Image.open(path)
        # the size from the header, checked here: Pillow's own guard (Image.MAX_IMAGE_PIXELS) is a setting of the
        # whole process, shared with every add-on, so it is neither changed nor relied on
        if img.width * img.height > MAX_PIXELS:
            img.close()
            raise Image.DecompressionBombError(img.size)
        try:
            orientation = int(img.getexif().get(0x0112, 1) or 1)
        except Exception:  # a damaged EXIF block must not stop the photo
            orientation = 1
        full = img.size if orientation <= 4 else img.size[::-1]
        if max_pixels and img.format == "JPEG" and img.width * img.height > max_pixels:
            scale = 2
            while img.width * img.height > max_pixels * scale * scale and scale < 8:
                scale *= 2
            img.draft(img.mode if img.mode in ("RGB", "L", "CMYK") else "RGB",
                      (-(-img.width // scale), -(-img.height // scale)))
        icc = img.info.get("icc_profile")
        img = ImageOps.exif_transpose(img)
        img.load()
        if icc and not img.info.get("icc_profile"):
            img.info["icc_profile"] = icc
    except Image.DecompressionBombError:
        raise InputError(f"'{name}' is too large (over {MAX_PIXELS // 1_000_000} megapixels): scale it down.") from None
    except UnidentifiedImageError:
        raise InputError(f"'{name}' is not an image Pillow can read (damaged or not a photo).") from None
    except (OSError, SyntaxError, ValueError) as err:
        raise InputError(f"'{name}' is damaged or truncated and cannot be read ({err}).") from None
    return img, orientation, full


def _rescale_wide(img):
    """16- and 32-bit greyscale ("I;16", "I") and float ("F") images as 8-bit "L" (Pillow would clip them)."""
    from PIL import Image

    a = np.asarray(img)
    if img.mode == "F":
        top = 1.0 if float(np.nanmax(a)) <= 1.0 else 255.0
        return Image.fromarray(np.clip(a * (255.0 / top) + 0.5, 0, 255).astype(np.uint8))
    if img.mode.startswith("I;16") or int(a.max()) > 255:  # 16-bit: v → round(v / 257), in integers
        return Image.fromarray(((np.clip(a, 0, 65535).astype(np.uint32) + 128) // 257).astype(np.uint8))
    return Image.fromarray(np.clip(a, 0, 255).astype(np.uint8))


def _is_srgb(profile):
    from PIL import ImageCms

    try:
        desc = ImageCms.getProfileDescription(profile) or ""
    except ImageCms.PyCMSError:
        return False
    return desc.strip().lower().startswith("srgb")


def _split_alpha(img):
    """(colour image without alpha, alpha array or None) for any Pillow mode."""
    mode = img.mode
    if mode in ("RGBA", "LA", "PA", "RGBa", "La") or (mode == "P" and "transparency" in img.info):
        rgba = img.convert("RGBA")
        return rgba.convert("RGB"), np.asarray(rgba.getchannel("A"))
    if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I", "F"):
        return _rescale_wide(img), None
    return img, None


def _to_srgb(img, path, warnings, info):
    """RGB 8-bit in sRGB: an embedded non-sRGB profile converted, CMYK and the rest through Pillow."""
    from PIL import ImageCms

    icc = img.info.get("icc_profile")
    if img.mode not in ("RGB", "CMYK", "L"):  # palette, bilevel, YCbCr, …: Pillow's own conversion first
        img = img.convert("RGB")
        img.info["icc_profile"] = icc
    if icc:
        try:
            src = ImageCms.ImageCmsProfile(io.BytesIO(icc))
            info["icc_profile"] = (ImageCms.getProfileDescription(src) or "").strip()
            if img.mode == "CMYK" or not _is_srgb(src):
                out = ImageCms.profileToProfile(img, src, ImageCms.createProfile("sRGB"),
                                                renderingIntent=ImageCms.Intent.PERCEPTUAL, outputMode="RGB")
                info["converted_from"] = info["icc_profile"]
                return out
        except (ImageCms.PyCMSError, OSError, ValueError, TypeError):
            warnings.append(f"The colour profile embedded in {os.path.basename(path)} could not be read; "
                            "its colours are taken as sRGB.")
    return img.convert("RGB") if img.mode != "RGB" else img


def upright_image(path, max_side=None):
    """The photo as the user sees it: a Pillow RGB image, EXIF orientation applied, in sRGB (and downscaled to
    ``max_side`` on its long side when given). For previews and the camera background."""
    from PIL import Image

    img, _, _ = _open_image(path, max_pixels=UPRIGHT_DECODE_AREA * max_side * max_side if max_side else None)
    rgb_img, _ = _split_alpha(img)
    out = _to_srgb(rgb_img, path, [], {})
    if max_side and max(out.size) > max_side:
        s = max_side / max(out.size)
        out = out.resize((max(1, round(out.width * s)), max(1, round(out.height * s))), Image.LANCZOS)
    return out


# ------------------------------------------------------------------------------------------ masks


def _small(values, side=MASK_CHECK_SIDE):
    step = max(1, int(np.ceil(max(values.shape) / side)))
    return values[::step, ::step]


def _region_share(binary):
    """Share of the True pixels in the largest connected region (on a small copy)."""
    from scipy import ndimage

    labels, n = ndimage.label(binary)
    if n == 0:
        return 0.0
    sizes = np.bincount(labels.ravel())[1:]
    return float(sizes.max() / sizes.sum())


def _grey_share(values):
    v = values.astype(np.float32) / 255.0
    return float(((v > GREY_LO) & (v < GREY_HI)).mean())


def alpha_mask_problem(alpha):
    """Why an alpha channel (H×W uint8) does not cut a person out, or None when it does."""
    a = _small(alpha)
    transparent = float((a < 128).mean())
    if transparent < CUTOUT_MIN_TRANSPARENT:
        return (f"only {100 * transparent:.1f}% of it is transparent" if transparent > 0
                else "it is fully opaque")
    if float((a >= 128).mean()) < CUTOUT_MIN_OPAQUE:
        return "it is almost entirely transparent"
    grey = _grey_share(a)
    if grey > MASK_MAX_GREY:
        return f"{100 * grey:.0f}% of it is half-transparent, not a cut-out"
    share = _region_share(a >= 128)
    if share < CUTOUT_MAIN_REGION:
        return f"its opaque part is scattered (the largest region holds only {100 * share:.0f}% of it)"
    return None


def mask_file_problem(values, photo_shape):
    """Why a mask file's values (H×W uint8) cannot be the person mask of a photo of ``photo_shape``, or None."""
    if values.shape != tuple(photo_shape):
        return (f"it is {values.shape[1]}×{values.shape[0]} px but the photo is "
                f"{photo_shape[1]}×{photo_shape[0]} px")
    v = _small(values)
    grey = _grey_share(v)
    if grey > MASK_MAX_GREY:
        return f"it is not black and white ({100 * grey:.0f}% of it is grey)"
    fg = float((v >= 128).mean())
    if fg < CUTOUT_MIN_OPAQUE:
        return "it is empty (all black)"
    if fg > 1.0 - CUTOUT_MIN_OPAQUE:
        return "it covers the whole photo (all white)"
    share = _region_share(v >= 128)
    if share < CUTOUT_MAIN_REGION:
        return f"its white part is scattered (the largest region holds only {100 * share:.0f}% of it)"
    return None


def _fit_mask(values, shape):
    """A full-size mask's values → a bool mask of the photo as read (a JPEG decoded at a reduced scale)."""
    from PIL import Image

    if values.shape == tuple(shape):
        return values >= 128
    small = Image.fromarray(values).resize((shape[1], shape[0]), Image.BOX)
    return np.asarray(small) >= 128


def _read_mask_file(mpath):
    """A mask file's values as H×W uint8 (its alpha when it has a real one, else its grey level)."""
    img, _, _ = _open_image(mpath)
    colour, alpha = _split_alpha(img)
    if alpha is not None and alpha.min() < 128:
        return alpha
    return np.asarray(colour.convert("L"))


# ------------------------------------------------------------------------------------------ public


def load_photo(path):
    """Load ``path`` as a Photo; a real cut-out alpha, or a good ``<name>_mask.png`` beside it, becomes the mask."""
    check_photo_path(path)
    name = os.path.basename(path)
    img, orientation, full = _open_image(path, max_pixels=MAX_DECODE_PIXELS)
    if min(img.size) < MIN_SIDE:
        raise InputError(f"'{name}' is only {img.size[0]}×{img.size[1]} px: use a photo at least {MIN_SIDE} px on each side.")
    warnings = []
    info = {"mode": img.mode, "orientation": orientation, "size": list(full), "read_size": list(img.size),
            "bits": 16 if img.mode.startswith("I;16") or img.mode == "I" else 8}

    colour, alpha = _split_alpha(img)
    del img
    colour = _to_srgb(colour, path, warnings, info)
    mask, source = None, None
    if alpha is not None:
        why = alpha_mask_problem(alpha)
        if why is None:
            mask, source = alpha >= 128, "alpha"
        elif alpha.min() < 128:  # an all-opaque alpha says nothing and needs no word
            warnings.append(f"The transparency of {name} was not used as the person mask: {why}.")
    del alpha

    mpath = mask_path_for(path)
    if os.path.isfile(mpath):
        mname = os.path.basename(mpath)
        if mask is not None:
            warnings.append(f"{mname} was not used: the photo's own transparency already cuts the person out.")
        else:
            try:
                values = _read_mask_file(mpath)
                why = mask_file_problem(values, (full[1], full[0]))
            except InputError as err:
                values, why = None, str(err).rstrip(".")
            if why is None:
                mask, source = _fit_mask(values, (colour.height, colour.width)), "file"
            else:
                warnings.append(f"The mask file {mname} was ignored: {why}.")

    rgb = np.asarray(colour)
    del colour  # a 48 MP photo: free the decoded image before the float copy
    out = rgb.astype(np.float32)
    del rgb
    out *= np.float32(1.0 / 255.0)  # in place: one float copy of a huge photo, not two
    return Photo(path, out, mask, source, warnings, info)

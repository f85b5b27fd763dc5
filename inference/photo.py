"""Reading a user's photo into an RGB array (and its mask, when the photo brings one).

Pillow reads the file; EXIF orientation is applied so the array is what the user sees. The checks here
fail with a message that names the file, before any heavy work starts.
"""

import os

import numpy as np

from ..errors import InputError

PHOTO_EXTENSIONS = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")
MIN_SIDE = 64  # smaller images cannot hold a 128 px person
MAX_PIXELS = 100_000_000  # above this Pillow's decompression-bomb guard is right to refuse


class Photo:
    """An RGB photo as float32 in [0, 1] (H×W×3), with an optional person mask (H×W bool)."""

    def __init__(self, path, rgb, mask=None, mask_source=None):
        self.path = path
        self.rgb = rgb
        self.mask = mask
        self.mask_source = mask_source  # "alpha", "file" or None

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


def _open_image(path):
    from PIL import Image, ImageOps, UnidentifiedImageError

    name = os.path.basename(path)
    Image.MAX_IMAGE_PIXELS = MAX_PIXELS
    try:
        img = Image.open(path)
        img = ImageOps.exif_transpose(img)
        img.load()
    except Image.DecompressionBombError:
        raise InputError(f"'{name}' is too large (over {MAX_PIXELS // 1_000_000} megapixels): scale it down.") from None
    except UnidentifiedImageError:
        raise InputError(f"'{name}' is not an image Pillow can read (damaged or not a photo).") from None
    except (OSError, SyntaxError, ValueError) as err:
        raise InputError(f"'{name}' is damaged or truncated and cannot be read ({err}).") from None
    return img


def load_photo(path):
    """Load ``path`` as a Photo; its alpha channel, or ``<name>_mask.png`` beside it, becomes the mask."""
    check_photo_path(path)
    name = os.path.basename(path)
    img = _open_image(path)
    if min(img.size) < MIN_SIDE:
        raise InputError(f"'{name}' is only {img.size[0]}×{img.size[1]} px: use a photo at least {MIN_SIDE} px on each side.")

    mask = None
    source = None
    if img.mode in ("RGBA", "LA", "PA") or (img.mode == "P" and "transparency" in img.info):
        rgba = np.asarray(img.convert("RGBA"))
        alpha = rgba[..., 3]
        if alpha.min() < 128 <= alpha.max():  # an alpha that is all opaque says nothing about the person
            mask = alpha >= 128
            source = "alpha"
        rgb = rgba[..., :3]
    else:
        rgb = np.asarray(img.convert("RGB"))

    mpath = mask_path_for(path)
    if mask is None and os.path.isfile(mpath):
        mimg = _open_image(mpath)
        m = np.asarray(mimg.convert("L"))
        if m.shape != rgb.shape[:2]:
            raise InputError(
                f"The mask '{os.path.basename(mpath)}' is {m.shape[1]}×{m.shape[0]} px but the photo is "
                f"{rgb.shape[1]}×{rgb.shape[0]} px: they must match."
            )
        mask = m >= 128
        source = "file"

    del img  # a 48 MP photo: free the decoded image before the float copy
    out = rgb.astype(np.float32)
    del rgb
    out *= np.float32(1.0 / 255.0)  # in place: one float copy of a huge photo, not two
    return Photo(path, out, mask, source)

"""HMR (SPIN) runner: SPIN's crop and normalisation → SMPL θ (rotation matrices), β, camera.

Preprocessing follows SPIN (``utils/imutils.crop`` as its datasets and demo call it):
- the window: a square of side 1.2 × the larger side of the mask's bounding box (SPIN's training boxes are
  rescaled by 1.2), around the box centre; its corners are truncated to integers as SPIN's ``crop`` does, so
  the window can be one pixel wider than high or the reverse; outside the photo it is black;
- contrast stretch: SPIN resizes with ``scipy.misc.imresize``, which first maps the window's own minimum and
  maximum (over all channels, black padding included) to 0 and 255;
- resize to 224 × 224 with Pillow's bilinear filter (antialiased when shrinking), then ImageNet mean/std.
tests/pure/test_learned_goldens.py compares the result with SPIN's own crop on the committed photos.

SPIN's outputs live in a camera frame with x right, y down (image rows) and z away from the camera; its
weak-perspective camera [s, tx, ty] maps a posed SMPL point (X, Y, Z) to the HMR crop's NDC as
x = s·(X + tx), y = s·(Y + ty) (NDC spans [-1, 1] over the crop). PIFu crops its own window
(``pifu.person_box``); ``smpl_to_pifu`` goes from one window to the other through photo pixels.
"""

from dataclasses import dataclass

import numpy as np

from ...errors import ModelError
from . import registry
from .pifu import CropBox, mask_extent

HMR_SIZE = 224
SPIN_RESCALE = 1.2  # SPIN's crops: 1.2 × the person's bounding box
IMG_NORM_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMG_NORM_STD = np.array([0.229, 0.224, 0.225], np.float32)


@dataclass
class HMRResult:
    rotmats: np.ndarray  # (24, 3, 3) SMPL joint rotations, global orientation first (SPIN's camera frame)
    betas: np.ndarray  # (10,)
    camera: np.ndarray  # (3,) weak perspective [s, tx, ty]

    @property
    def axis_angle(self):
        return rotmat_to_axis_angle(self.rotmats)


def spin_box(mask, rescale=SPIN_RESCALE):
    """SPIN's crop window around the person in ``mask`` (H×W bool): centre = bounding-box corner + size / 2,
    side = rescale × max(width, height), corners truncated toward zero (``int``) as SPIN's crop does."""
    rmin, rmax, cmin, cmax = mask_extent(mask)
    w, h = int(cmax) + 1 - int(cmin), int(rmax) + 1 - int(rmin)
    cx, cy = cmin + 0.5 * w, rmin + 0.5 * h
    size = max(rescale * max(w, h), 8.0)
    x0, x1 = int(cx - size / 2), int(cx + size / 2)
    y0, y1 = int(cy - size / 2), int(cy + size / 2)
    return CropBox(0.5 * (x0 + x1), 0.5 * (y0 + y1), float(x1 - x0), float(y1 - y0))


def _window(image, box):
    """The integer window ``box`` of ``image`` (H×W×C), black outside the photo (float32)."""
    h, w = image.shape[:2]
    x0, y0 = int(round(box.cx - box.side / 2)), int(round(box.cy - box.height / 2))
    win = np.zeros((int(round(box.height)), int(round(box.side)), image.shape[2]), np.float32)
    sx0, sy0 = max(x0, 0), max(y0, 0)
    sx1, sy1 = min(x0 + win.shape[1], w), min(y0 + win.shape[0], h)
    if sx1 > sx0 and sy1 > sy0:
        win[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = image[sy0:sy1, sx0:sx1]
    return win


def spin_crop(rgb, box, size=HMR_SIZE):
    """SPIN's crop of ``rgb`` (float in [0, 1]): the window, contrast-stretched to its own min..max, resized
    to size×size (Pillow bilinear). The stretch is affine, so it is applied after the (linear) resize."""
    from PIL import Image

    win = _window(np.clip(rgb, 0.0, 1.0).astype(np.float32), box)
    lo, hi = float(win.min()), float(win.max())
    scale = 1.0 / (hi - lo) if hi > lo else 255.0  # scipy's bytescale: a flat window keeps a unit range
    out = np.empty((size, size, 3), np.float32)
    for c in range(3):
        plane = Image.fromarray(np.ascontiguousarray(win[..., c]))  # float32 → mode F
        out[..., c] = np.asarray(plane.resize((size, size), Image.BILINEAR))
    return np.clip((out - lo) * scale, 0.0, 1.0)


def hmr_input(rgb, mask=None, box=None):
    """(1, 3, 224, 224) float32: SPIN's crop around the person, ImageNet-normalised (background kept)."""
    box = box or spin_box(mask)
    img = (spin_crop(rgb, box) - IMG_NORM_MEAN) / IMG_NORM_STD
    return np.ascontiguousarray(img.transpose(2, 0, 1)[None].astype(np.float32)), box


def rotmat_to_axis_angle(R):
    """(..., 3, 3) rotation matrices → (..., 3) axis-angle (robust near 0 and π)."""
    R = np.asarray(R, np.float64)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(angle)
    small = s > 1e-6
    axis = np.where(small[..., None], w / np.where(small, 2 * s, 1.0)[..., None], 0.0)
    # near π: axis from the symmetric part
    near_pi = (~small) & (angle > 1.0)
    if np.any(near_pi):
        B = (R[near_pi] + np.eye(3)) / 2.0
        diag = np.sqrt(np.clip(np.diagonal(B, axis1=-2, axis2=-1), 0, None))
        k = np.argmax(diag, axis=-1)
        col = B[np.arange(len(k)), :, k]
        ax = col / np.linalg.norm(col, axis=-1, keepdims=True)
        axis[near_pi] = ax
    return axis * angle[..., None]


class HMR:
    def __init__(self, models_dir=None, threads=0, path=None):
        self.session = registry.open_model("hmr", models_dir, path, threads)

    def predict(self, image, validate=True):
        """Run on a (1, 3, 224, 224) input; ``validate`` checks the outputs are usable (rotations, s > 0)."""
        out = registry.run_checked(self.session, {"image": np.ascontiguousarray(image, np.float32)},
                                   "HMR / SPIN pose and shape regressor")
        rot = out["rotmat"][0].astype(np.float64)
        ortho = np.abs(np.einsum("jab,jac->jbc", rot, rot) - np.eye(3)).max()
        det = np.linalg.det(rot)
        if validate and (ortho > 1e-3 or np.abs(det - 1).max() > 1e-3):
            raise ModelError("HMR / SPIN pose and shape regressor: output 'rotmat' is not a set of rotation "
                             f"matrices (orthogonality error {ortho:.3g}); the model file is not an HMR export")
        cam = out["camera"][0].astype(np.float64)
        if validate and not cam[0] > 1e-6:
            raise ModelError(f"HMR / SPIN pose and shape regressor: camera scale {cam[0]:.3g} is not positive")
        return HMRResult(rot, out["betas"][0].astype(np.float64), cam)


def crop_to_crop(hmr_box, pifu_box):
    """(a, b): HMR crop NDC (x, y down) → PIFu crop NDC (x, y down) is a·ndc + b per axis (through photo
    pixels); both boxes None: the same window (a = 1, b = 0)."""
    if hmr_box is None and pifu_box is None:
        return np.ones(2), np.zeros(2)
    a = hmr_box.half / pifu_box.half
    b = (np.array([hmr_box.cx, hmr_box.cy]) - (pifu_box.cx, pifu_box.cy)) / pifu_box.half
    return a, b


def smpl_to_pifu(points, camera, hmr_box=None, pifu_box=None):
    """Posed SMPL points (N, 3) in SPIN's camera frame → PIFu's normalised space via the weak-perspective
    camera, from the HMR window to the PIFu window. Depth keeps the metric-to-NDC scale (the mean of the two
    axes' scales when SPIN's window is a pixel off square) and is centred on the body."""
    s, tx, ty = camera
    a, b = crop_to_crop(hmr_box, pifu_box)
    p = np.asarray(points, np.float64)
    x = a[0] * s * (p[:, 0] + tx) + b[0]
    y = -(a[1] * s * (p[:, 1] + ty) + b[1])
    z = -s * a.mean() * (p[:, 2] - p[:, 2].mean())
    return np.stack([x, y, z], 1)

"""HMR (SPIN) runner: 224×224 crop with ImageNet statistics → SMPL θ (rotation matrices), β, camera.

SPIN's outputs live in a camera frame with x right, y down (image rows) and z away from the camera; its
weak-perspective camera [s, tx, ty] maps a posed SMPL point (X, Y, Z) to crop NDC as
x = s·(X + tx), y = s·(Y + ty) (NDC spans [-1, 1] over the crop). We crop the same square box for PIFu and
HMR, so both share those NDC and ``smpl_to_pifu`` places the body in PIFu's normalised space directly.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from . import model_registry as registry
from .pifu import crop_square, person_box

HMR_SIZE = 224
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


def hmr_input(rgb, mask=None, box=None):
    """(1, 3, 224, 224) float32: the square person crop, ImageNet-normalised (background kept, as SPIN)."""
    box = box or person_box(mask)
    crop = np.clip(crop_square(rgb.astype(np.float32), box, HMR_SIZE), 0.0, 1.0)
    img = (crop - IMG_NORM_MEAN) / IMG_NORM_STD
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


def smpl_to_pifu(points, camera, crop_scale=1.0):
    """Posed SMPL points (N, 3) in SPIN's camera frame → PIFu's normalised space via the weak-perspective
    camera (same crop box). Depth keeps the metric-to-NDC scale s and is centred on the body.
    ``crop_scale`` = HMR crop side / PIFu crop side (1 when both use the same box)."""
    s, tx, ty = camera
    p = np.asarray(points, np.float64)
    x = s * (p[:, 0] + tx) * crop_scale
    y = -s * (p[:, 1] + ty) * crop_scale
    z = -s * (p[:, 2] - p[:, 2].mean()) * crop_scale
    return np.stack([x, y, z], 1)

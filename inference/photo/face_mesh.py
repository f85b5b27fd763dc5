"""MediaPipe's face mesh landmark model (the shipped ONNX conversion of face_landmark.tflite from the mediapipe
0.10.14 wheel, Apache-2.0) on onnxruntime: 468 face points in photo pixels, for the texture's face alignment.

The model takes a 192×192 RGB crop in [0, 1] of an upright face filling most of it and returns 468 × (x, y, z) in
crop pixels and a face-presence logit (``conv2d_21``, ``conv2d_31``; checked against the TFLite interpreter,
tests/pure/test_face_mesh_parity.py). BlazePose's face landmarks (eyes, ears, mouth corners) give the first crop,
like mediapipe's pose-to-face tracking: centred between the eyes and the mouth, turned so the eyes are level, its
side ``FACE_ROI_SCALE`` × the face's size; the crop is then taken again from the face mesh's own points (their box
grown by ``REFINE_SCALE``, mediapipe's landmarks-to-ROI rule) ``FACE_REFINE_STEPS`` times, which is where most of the
accuracy comes from.
"""

from dataclasses import dataclass

import numpy as np

from ...geometry.image import sample_pixels
from ..sessions import CropModel
from .tuning import EYES_MOUTH_FACTOR, FACE_REFINE_STEPS, FACE_ROI_SCALE, MIN_FACE_PX, MIN_PRESENCE, REFINE_SCALE

INPUT_SIZE = 192
MODEL_FILE = "face_landmark.onnx"
N_POINTS = 468

# face mesh indices of features the texture aligns (the subject's left and right, as BlazePose names them)
RIGHT_EYE_OUTER, RIGHT_EYE_INNER, LEFT_EYE_INNER, LEFT_EYE_OUTER = 33, 133, 362, 263
MOUTH_RIGHT, MOUTH_LEFT, NOSE_TIP = 61, 291, 1


@dataclass
class FaceMesh:
    points: np.ndarray     # (468, 3) x, y photo pixels; z relative depth in the same scale
    presence: float        # probability that the crop held a face
    size_px: float         # side of the last crop, photo pixels


def _crop_frame(centre, side, angle):
    """2×3 affine map from crop pixels (192², pixel centres at +0.5) to photo pixels: a square of ``side`` photo
    pixels about ``centre``, turned by ``angle`` radians (the crop's x axis along the photo's (cos, sin))."""
    c, s = np.cos(angle), np.sin(angle)
    k = side / INPUT_SIZE
    A = np.array([[c * k, -s * k], [s * k, c * k]])
    t = np.asarray(centre, dtype=np.float64) - A @ np.array([INPUT_SIZE / 2.0, INPUT_SIZE / 2.0])
    return np.concatenate([A, t[:, None]], axis=1)


def crop(photo, M):
    """The 192×192 crop of ``photo`` (H×W×3 floats in [0, 1]) through the affine map ``M`` (crop → photo pixels),
    bilinear; zero outside the photo."""
    g = np.arange(INPUT_SIZE) + 0.5
    xx, yy = np.meshgrid(g, g)
    pts = np.stack([xx.ravel(), yy.ravel()], 1) @ M[:, :2].T + M[:, 2]
    H, W = photo.shape[:2]
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < W) & (pts[:, 1] >= 0) & (pts[:, 1] < H)
    out = np.zeros((len(pts), 3), np.float32)
    out[inside] = sample_pixels(photo, pts[inside])[:, :3]
    return out.reshape(INPUT_SIZE, INPUT_SIZE, 3)


class FaceLandmarker(CropModel):
    """The face mesh model (192×192×3 crops); its onnxruntime session is built once per (file, threads) and shared."""

    MODEL_FILE, INPUT_SIZE, LABEL = MODEL_FILE, INPUT_SIZE, "The face mesh model"

    def points(self, crop_rgb):
        """(468, 3) crop-pixel points and the presence probability of one crop."""
        raw = self.run_raw(crop_rgb)
        pts = np.asarray(raw["conv2d_21"], dtype=np.float64).reshape(N_POINTS, 3)
        logit = float(np.asarray(raw["conv2d_31"]).ravel()[0])
        return pts, 1.0 / (1.0 + np.exp(-np.clip(logit, -80, 80)))


def _roi_from_pose(lm):
    """(centre, side, angle) of the first crop from BlazePose's 33 landmarks (photo pixels)."""
    eyes_l, eyes_r = lm[2], lm[5]
    mouth = 0.5 * (lm[9] + lm[10])
    eyes = 0.5 * (eyes_l + eyes_r)
    size = max(np.linalg.norm(eyes_l - eyes_r), EYES_MOUTH_FACTOR * np.linalg.norm(eyes - mouth))
    d = eyes_l - eyes_r            # the subject's right eye is on the image's left in a frontal view
    return 0.5 * (eyes + mouth), FACE_ROI_SCALE * size, float(np.arctan2(d[1], d[0]))


def _roi_from_mesh(pts):
    """(centre, side, angle) of the next crop from the face mesh's own points (photo pixels)."""
    d = pts[LEFT_EYE_OUTER, :2] - pts[RIGHT_EYE_OUTER, :2]
    angle = float(np.arctan2(d[1], d[0]))
    c, s = np.cos(-angle), np.sin(-angle)
    R = np.array([[c, -s], [s, c]])
    q = pts[:, :2] @ R.T                         # points in the face's upright frame
    lo, hi = q.min(0), q.max(0)
    centre = 0.5 * (lo + hi) @ R                 # back to the photo frame
    return centre, REFINE_SCALE * float(max(hi - lo)), angle


def detect_face_mesh(photo_rgb, landmarks2d, visibility=None, model=None):
    """The face mesh of the person whose BlazePose landmarks (33×2 photo pixels) are given, or None when their face
    is not in view (face landmarks not visible, too small, or the model sees no face)."""
    lm = np.asarray(landmarks2d, dtype=np.float64)
    if visibility is not None and np.min(np.asarray(visibility)[[2, 5, 9, 10]]) < MIN_PRESENCE:
        return None
    centre, side, angle = _roi_from_pose(lm)
    if side < FACE_ROI_SCALE * MIN_FACE_PX / 2:
        return None
    model = model or default_model()
    photo = np.asarray(photo_rgb)
    pts = None
    for _ in range(1 + FACE_REFINE_STEPS):
        M = _crop_frame(centre, side, angle)
        p, presence = model.points(crop(photo, M))
        if presence < MIN_PRESENCE:
            return None
        pts = np.concatenate([p[:, :2] @ M[:, :2].T + M[:, 2], p[:, 2:] * side / INPUT_SIZE], axis=1)
        centre, side, angle = _roi_from_mesh(pts)
    return FaceMesh(points=pts, presence=presence, size_px=side)


_DEFAULT = {}


def default_model(threads=None):
    """The shipped model (checksum-verified), shared across calls."""
    if threads not in _DEFAULT:
        _DEFAULT[threads] = FaceLandmarker(threads=threads)
    return _DEFAULT[threads]

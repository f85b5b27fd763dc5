"""BlazePose GHUM full (the shipped ONNX conversion of mediapipe's pose_landmark_full) on onnxruntime.

One call takes a 256×256 RGB crop (float32 in [0, 1]) and returns, in that crop's frame:
33 body landmarks (x, y in crop pixels with pixel j spanning [j, j+1); z relative depth in the same
scale; visibility and presence as probabilities), the pose flag (probability that a person fills the
crop), the segmentation logits (256×256; > 0 means person) and 33 world landmarks (metres,
origin between the hips, y down as in mediapipe).

Output decoding, checked against the TFLite interpreter: ``Identity`` holds 39×5 values whose last two
columns are logits (sigmoid applied here); ``Identity_1`` is already a probability; ``Identity_2`` is a
logit map; ``Identity_4`` holds 39×3 world coordinates. Rows 33–38 are auxiliary points; rows 33/34
(hip centre and a full-body scale point) give mediapipe's next region of interest.
"""

from functools import lru_cache

import numpy as np

from ..sessions import CropModel

INPUT_SIZE = 256
MODEL_FILE = "pose_landmark_full.onnx"
N_LANDMARKS = 33

LANDMARK_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_foot_index", "right_foot_index",
)

# BlazePose index of each COCO-17 keypoint (nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles).
COCO17_FROM_BLAZEPOSE = (0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.clip(x, -80.0, 80.0)))


class PoseOutput:
    """Decoded outputs of one 256×256 crop (all in the crop's pixel frame)."""

    __slots__ = ("landmarks", "visibility", "presence", "pose_flag", "seg_logits", "world", "aux")

    def __init__(self, raw):
        lm = np.asarray(raw["Identity"], dtype=np.float32).reshape(-1, 5)
        self.landmarks = lm[:N_LANDMARKS, :3].copy()  # x, y, z
        self.visibility = _sigmoid(lm[:N_LANDMARKS, 3])
        self.presence = _sigmoid(lm[:N_LANDMARKS, 4])
        self.aux = lm[N_LANDMARKS:, :3].copy()  # 6 auxiliary points (33: hip centre, 34: scale point)
        self.pose_flag = float(np.asarray(raw["Identity_1"]).reshape(-1)[0])
        self.seg_logits = np.asarray(raw["Identity_2"], dtype=np.float32).reshape(INPUT_SIZE, INPUT_SIZE)
        self.world = np.asarray(raw["Identity_4"], dtype=np.float32).reshape(-1, 3)[:N_LANDMARKS].copy()


class BlazePose(CropModel):
    """The landmark model (256×256×3 crops); the onnxruntime session is built once per (file, threads) and shared."""

    MODEL_FILE, INPUT_SIZE, LABEL = MODEL_FILE, INPUT_SIZE, "The pose model"

    def __call__(self, crop):
        return PoseOutput(self.run_raw(crop))


@lru_cache(maxsize=2)
def default_model(threads=None):
    """The shipped model (checksum-verified), shared across calls."""
    return BlazePose(threads=threads)

"""PIFu runner: upstream's crop and normalisation, the image encoders, chunked point queries.

Preprocessing follows PIFu's own tools (``apps/crop_img.py``, then ``apps/eval.py``), step by step:
- crop: a square of side 2·(int(1.138·(rmax − rmin)) // 2) around the integer centre ((cmin + cmax) // 2,
  (rmin + rmax) // 2) of the mask's bounding box (row / column indices); rows outside the photo are black;
  columns are kept only within ``min(cx, W − cx, half side)`` of the centre (the tool clips the width to the
  nearer photo border and to the height, and pads the rest black);
- resize to 512 × 512 by bilinear interpolation at pixel centres without antialiasing (OpenCV's INTER_LINEAR),
  the photo and the mask alike;
- mask: the resized mask above 100/255 once rounded to uint8 (≥ 100.5/255), eroded by a 3 × 3 square (the tool writes that binary mask; eval.py's
  resize of a 512² mask is the identity, so the soft values never reach the net);
- normalise (x − 0.5) / 0.5 and multiply by the mask (the background becomes 0).
tests/pure/test_learned_goldens.py compares each step with the upstream tool's output on the committed photos.
Points live in PIFu's normalised space: [-1, 1]³, x right, y up, z towards the camera; the crop's pixel
(u, v) (pixel centres at +0.5) is at x = (u − cx) / (side / 2), y = −(v − cy) / (side / 2).
"""

from dataclasses import dataclass

import numpy as np

from ...errors import InputError, ModelError
from ..photo.framing import bbox
from . import registry

PIFU_SIZE = 512
CROP_HEIGHT_FACTOR = 1.138  # PIFu's crop tool: square side / person height
MASK_THRESHOLD = 100.5 / 255  # the crop tool keeps resized uint8 mask values above 100: rounded, ≥ 100.5
DEFAULT_CHUNK = 16384  # points per query run: ~0.4 GB of activations in the geometry MLP


@dataclass(frozen=True)
class CropBox:
    """A crop window in photo pixels (pixel centres at +0.5): centre (cx, cy), width ``side`` and height
    ``side_y`` (None: square); maps photo pixels ↔ crop NDC. ``clip_x``: the photo columns [x0, x1) the crop
    keeps (PIFu's tool blacks out the rest); None keeps all."""

    cx: float
    cy: float
    side: float
    side_y: float = None
    clip_x: tuple = None

    @property
    def height(self):
        return self.side if self.side_y is None else self.side_y

    @property
    def half(self):
        return np.array([self.side / 2.0, self.height / 2.0])

    def pixels_to_ndc(self, uv):
        uv = np.asarray(uv, np.float64)
        return (uv - (self.cx, self.cy)) / self.half

    def ndc_to_pixels(self, ndc):
        return np.asarray(ndc, np.float64) * self.half + (self.cx, self.cy)


def mask_extent(mask):
    """(first row, last row, first column, last column) of the person mask; InputError when there is none."""
    if mask is None:
        raise InputError("The learned path needs a person mask (the photo's alpha, a <name>_mask.png, "
                         "or the built-in segmentation).")
    box = bbox(np.asarray(mask))
    if box is None:
        raise InputError("The person mask is empty: no person to reconstruct.")
    c0, r0, c1, r1 = box
    return r0, r1 - 1, c0, c1 - 1


def person_box(mask, factor=CROP_HEIGHT_FACTOR):
    """PIFu's crop window around the person in ``mask`` (H×W bool); InputError if the mask is empty."""
    rmin, rmax, cmin, cmax = mask_extent(mask)
    cx, cy = (int(cmin) + int(cmax)) // 2, (int(rmin) + int(rmax)) // 2
    hh = max(int(factor * (rmax - rmin)) // 2, 4)
    dw = min(cx, mask.shape[1] - cx, hh)
    return CropBox(float(cx), float(cy), float(2 * hh), clip_x=(cx - dw, cx + dw))


def clips_person(box, mask):
    """True when person pixels fall outside the columns the crop keeps (a person wider than the square)."""
    if box.clip_x is None:
        return False
    _, _, cmin, cmax = mask_extent(mask)
    return bool(cmin < box.clip_x[0] or cmax >= box.clip_x[1])


def resize_linear(image, box, size):
    """The crop window of ``image`` (H×W×C) resized to size×size like OpenCV's INTER_LINEAR: each output pixel
    samples the window bilinearly at its centre, indices clamped to the window; window pixels outside the
    photo (or outside ``box.clip_x``) are 0. float32."""
    h, w = image.shape[:2]
    side_x, side_y = int(round(box.side)), int(round(box.height))
    left, top = int(round(box.cx - side_x / 2)), int(round(box.cy - side_y / 2))
    x0c, x1c = (0, w) if box.clip_x is None else (max(box.clip_x[0], 0), min(box.clip_x[1], w))

    def taps(n_src, n_dst):
        s = (np.arange(n_dst) + 0.5) * (n_src / n_dst) - 0.5
        i0 = np.floor(s).astype(np.int64)
        f = s - i0
        f[i0 < 0], i0[i0 < 0] = 0.0, 0
        last = i0 >= n_src - 1
        f[last], i0[last] = 0.0, n_src - 1
        return i0, np.minimum(i0 + 1, n_src - 1), f

    xa, xb, fx = taps(side_x, size)
    ya, yb, fy = taps(side_y, size)
    out = np.zeros((size, size, image.shape[2]), np.float32)
    for yi, wy in ((ya, 1.0 - fy), (yb, fy)):
        rows = top + yi
        rok = (rows >= 0) & (rows < h)
        for xi, wx in ((xa, 1.0 - fx), (xb, fx)):
            cols = left + xi
            cok = (cols >= x0c) & (cols < x1c)
            if not (rok.any() and cok.any()):
                continue
            vals = image[np.clip(rows, 0, h - 1)[:, None], np.clip(cols, 0, w - 1)[None, :]]
            weight = (wy * rok)[:, None] * (wx * cok)[None, :]
            out += (weight[..., None] * vals).astype(np.float32)
    return out


def pifu_input(rgb, mask, box=None):
    """(1, 3, 512, 512) float32 network input, the crop box, and the 512² crop mask (bool)."""
    from scipy.ndimage import binary_erosion

    box = box or person_box(mask)
    stacked = np.concatenate([np.clip(rgb, 0.0, 1.0).astype(np.float32), mask[..., None].astype(np.float32)],
                             axis=2)
    crop = resize_linear(stacked, box, PIFU_SIZE)
    m = binary_erosion(crop[..., 3] > MASK_THRESHOLD, np.ones((3, 3), bool), border_value=1)
    img = (crop[..., :3] - 0.5) / 0.5 * m[..., None]
    return np.ascontiguousarray(img.transpose(2, 0, 1)[None].astype(np.float32)), box, m


class PIFu:
    """The four PIFu graphs (colour optional): encode once, then query points in chunks."""

    def __init__(self, models_dir=None, threads=0, colour=True, paths=None, chunk=DEFAULT_CHUNK):
        paths = paths or {}
        self.chunk = int(chunk)
        keys = ["pifu_geometry_filter", "pifu_geometry_query"]
        if colour:
            keys += ["pifu_colour_filter", "pifu_colour_query"]
        self.sessions = {k: registry.open_model(k, models_dir, paths.get(k), threads) for k in keys}
        self.geometry_features = None
        self.colour_features = None
        self.points_evaluated = 0
        self.timings = {}

    def encode(self, image):
        """Run the image filters on a (1, 3, 512, 512) input from ``pifu_input``."""
        import time

        image = np.ascontiguousarray(image, np.float32)
        if "pifu_geometry_filter" not in self.sessions:
            raise RuntimeError("PIFu encoders were released")
        t = time.perf_counter()
        out = registry.run_checked(self.sessions["pifu_geometry_filter"], {"image": image},
                                   "PIFu geometry (image encoder)")
        self.geometry_features = out["features"]
        self.timings["geometry_encode_s"] = time.perf_counter() - t
        if "pifu_colour_filter" in self.sessions:
            t = time.perf_counter()
            out = registry.run_checked(self.sessions["pifu_colour_filter"],
                                       {"image": image, "geometry_features": self.geometry_features},
                                       "PIFu colour (image encoder)")
            self.colour_features = out["features"]
            self.timings["colour_encode_s"] = time.perf_counter() - t
        return self

    def release_encoders(self):
        """Drop the image-filter sessions (and their memory arenas) once the features are computed."""
        for k in ("pifu_geometry_filter", "pifu_colour_filter"):
            self.sessions.pop(k, None)

    def _query(self, key, features, points, out_name, what, channels):
        pts = np.asarray(points, np.float32).reshape(-1, 3)
        result = np.empty((pts.shape[0], channels), np.float32)
        sess = self.sessions[key]
        for start in range(0, pts.shape[0], self.chunk):
            part = np.ascontiguousarray(pts[start:start + self.chunk].T[None])
            out = registry.run_checked(sess, {"features": features, "points": part}, what)[out_name]
            if out.shape != (1, channels, part.shape[2]):
                raise ModelError(f"{what}: output '{out_name}' has shape {out.shape}, "
                                 f"expected (1, {channels}, {part.shape[2]})")
            result[start:start + part.shape[2]] = out[0].T
        return result

    def occupancy(self, points):
        """Occupancy in [0, 1] at points (N, 3) of PIFu's normalised space → (N,) float32."""
        if self.geometry_features is None:
            raise RuntimeError("PIFu.encode must run before occupancy queries")
        self.points_evaluated += len(points)
        return self._query("pifu_geometry_query", self.geometry_features, points, "occupancy",
                           "PIFu geometry (surface query)", 1)[:, 0]

    def colour(self, points):
        """RGB in [0, 1] at points (N, 3) → (N, 3) float32 (the back of the body included)."""
        if self.colour_features is None:
            raise ModelError("PIFu colour models are not loaded")
        return np.clip(self._query("pifu_colour_query", self.colour_features, points, "rgb",
                                   "PIFu colour (colour query)", 3), 0.0, 1.0)

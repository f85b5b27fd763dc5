"""The face in its place: the photo's eyes, nose and mouth are sampled onto the head's own eyes, nose and mouth.

The fitted head never sits exactly where the photo's head is (a few pixels of position, a few degrees of turn or tilt,
a face shaped a little differently), and projecting the photo straight onto it doubles the face: the photo's eyes
beside the head's own. The head's own facial features (inner and outer eye corners, mouth corners, and with
BlazePose the nose and the eyes' centres; Anny template vertices, ``FEATURES``) are projected through the photo
camera in the fitted pose and matched to where the photo shows them: the face mesh's points when the face mesh
model finds the face (``inference/photo/face_mesh.py``: 468 points from a face crop, within a pixel or two), else
BlazePose's face landmarks (0–6, 9, 10: coarse, from the whole-body crop, several pixels off on a turned face). A
small motion of the head (a turn about the features' centre, a scale and a shift across the view, with priors that
keep it small: ``ROT_PRIOR_PX``, ``SCALE_PRIOR_PX``) is fitted so the moved features project where the photo shows
them — a turn, unlike a flat warp, moves the nose, the eyes and the mouth corners by their own depths; head texels
sample the photo where their moved surface point projects, fully over the eyes, nose and mouth and fading
out towards the head's outline (``INNER``/``OUTER`` × the size of the features' box, from their centre), so the hair
and the neck still meet the rest of the head without a seam.

The map is only used when it can be trusted: at least ``MIN_POINTS`` features usable (weight ≥ ``MIN_VISIBILITY``)
whose head points the camera sees, and a correction under ``MAX_SHIFT`` of the face's size (larger ones mean the
landmarks are not of a face the camera sees, e.g. a person seen from behind; the face mesh, which confirms a face in
its own crop, may move the head further than BlazePose's landmarks may).
"""

from dataclasses import dataclass

import numpy as np

from ...inference.photo import face_mesh
from ...geometry.camera import project

from .tuning import (HEAD_MOTION_X_SCALE, INNER, MAX_SHIFT, MAX_SHIFT_OTHER, MIN_POINTS, MIN_VISIBILITY, OUTER,
                     ROT_PRIOR_PX, SCALE_PRIOR_PX)

# Anny template vertices whose mean is each facial feature (on the MakeHuman base mesh's own segmentation: the
# nose's front-most vertex; the skin's vertices at the extreme ends of the eyelid openings and of the lips' parting
# line, where a photo shows the corners;
# tests/pure/test_builtin_texture.py re-derives them from the anny package's segmentation map), and the feature's
# index among BlazePose's 33 landmarks and among the face mesh's 468 points (None: the face mesh has no such point)
FEATURES = (  # name, Anny vertices, BlazePose landmark, face mesh point
    ("nose", (297,), 0, None),
    ("left eye, inner corner", (7753,), 1, face_mesh.LEFT_EYE_INNER),
    ("left eye", (7753, 7738), 2, None),
    ("left eye, outer corner", (7738,), 3, face_mesh.LEFT_EYE_OUTER),
    ("right eye, inner corner", (1077,), 4, face_mesh.RIGHT_EYE_INNER),
    ("right eye", (1077, 1062), 5, None),
    ("right eye, outer corner", (1062,), 6, face_mesh.RIGHT_EYE_OUTER),
    ("mouth, left corner", (7256,), 9, face_mesh.MOUTH_LEFT),
    ("mouth, right corner", (527,), 10, face_mesh.MOUTH_RIGHT),
)


@dataclass
class FaceLandmarks:
    """What the face alignment needs: where the photo shows some facial features, and the head's own features in
    the photo pose (camera frame), row for row."""
    photo_px: np.ndarray     # (L, 2) photo pixels
    weights: np.ndarray      # (L,) trust in each (below MIN_VISIBILITY: not used)
    head_points: np.ndarray  # (L, 3) the head's own features, camera frame
    mouth: np.ndarray        # (L,) bool: the row is a mouth corner (the hair rule needs the mouth's level)
    source: str = ""


def _rows(verts, rows):
    v = np.asarray(verts)
    return (np.stack([v[list(FEATURES[i][1])].mean(axis=0) for i in rows]),
            np.array(["mouth" in FEATURES[i][0] for i in rows]))


def from_face_mesh(mesh, verts):
    """FaceLandmarks from a ``face_mesh.FaceMesh`` (its eye and mouth corners) for a mesh with Anny's topology."""
    rows = [i for i, f in enumerate(FEATURES) if f[3] is not None]
    pts, mouth = _rows(verts, rows)
    return FaceLandmarks(photo_px=np.asarray(mesh.points)[[FEATURES[i][3] for i in rows], :2],
                         weights=np.ones(len(rows)), head_points=pts, mouth=mouth, source="face mesh")


def from_blazepose(landmarks2d, visibility, verts):
    """FaceLandmarks from BlazePose's face landmarks for a mesh with Anny's topology."""
    rows = list(range(len(FEATURES)))
    ids = [FEATURES[i][2] for i in rows]
    pts, mouth = _rows(verts, rows)
    return FaceLandmarks(photo_px=np.asarray(landmarks2d, dtype=np.float64)[ids],
                         weights=np.asarray(visibility, dtype=np.float64)[ids], head_points=pts, mouth=mouth,
                         source="BlazePose")


@dataclass
class HeadMotion:
    """A small motion of the head: turn ``rotvec`` about ``centre``, scale by exp(``log_scale``), shift by ``shift``
    across the view (camera frame, metres)."""
    rotvec: np.ndarray
    log_scale: float
    shift: np.ndarray
    centre: np.ndarray

    @classmethod
    def of(cls, p, centre):
        return cls(rotvec=np.asarray(p[:3], dtype=np.float64), log_scale=float(p[5]),
                   shift=np.array([p[3], p[4], 0.0]), centre=np.asarray(centre, dtype=np.float64))

    def __call__(self, points):
        from ...geometry.rotations import rodrigues

        pts = np.asarray(points, dtype=np.float64)
        return self.centre + np.exp(self.log_scale) * (pts - self.centre) @ rodrigues(self.rotvec).T + self.shift


def _fit_head_motion(X, Q, w, camera, centre):
    """The ``HeadMotion`` that best takes the head's features ``X`` (L, 3, camera frame) to the photo's ``Q`` (L, 2
    px) through the camera, weighted by ``w``, with priors that keep it small."""
    from scipy.optimize import least_squares

    sw = np.sqrt(w)[:, None]

    def res(p):
        uv, _ = project(HeadMotion.of(p, centre)(X), camera)
        return np.concatenate([((uv - Q) * sw).ravel(), ROT_PRIOR_PX * p[:3], [SCALE_PRIOR_PX * p[5]]])

    p = least_squares(res, np.zeros(6), x_scale=np.array(HEAD_MOTION_X_SCALE)).x
    return HeadMotion.of(p, centre)


class FaceWarp:
    """Where head texels sample the photo (see the module docstring). ``active`` is False when not trusted."""

    def __init__(self, face, camera, visible_fn=None):
        self.active = False
        self.numbers = {}
        if face is None:
            return
        X = np.asarray(face.head_points, dtype=np.float64)
        P, _ = project(X, camera)
        Q = np.asarray(face.photo_px, dtype=np.float64)
        w = np.asarray(face.weights, dtype=np.float64)
        ok = w >= MIN_VISIBILITY
        if visible_fn is not None:
            ok &= visible_fn(X)
        self.numbers.update(face_points=int(ok.sum()), face_source=face.source)
        if ok.sum() < MIN_POINTS:
            return
        X, P, Q, w = X[ok], P[ok], Q[ok], w[ok]
        size = max(np.linalg.norm(P.max(0) - P.min(0)), 1.0)
        self.move = _fit_head_motion(X, Q, w, camera, X.mean(axis=0))
        mapped, _ = project(self.move(X), camera)
        shift = np.linalg.norm(mapped - P, axis=1).max() / size
        self.numbers.update(face_shift=float(shift),
                            face_residual_px=float(np.sqrt(np.average(np.sum((mapped - Q) ** 2, 1), weights=w))),
                            face_error_before_px=float(np.sqrt(np.average(np.sum((P - Q) ** 2, 1), weights=w))))
        if shift > MAX_SHIFT.get(face.source, MAX_SHIFT_OTHER):
            return
        self.camera = camera
        self.centre = np.average(P, axis=0, weights=w)
        self.radius = size
        self.active = True

    def __call__(self, points, uv, on_head):
        """Photo pixels at which the surface points ``points`` (N, 3, camera frame) projecting to ``uv`` (N, 2) take
        their colour; ``on_head`` (N,) bool selects the head's points (the others keep ``uv``)."""
        if not self.active:
            return uv
        out = np.array(uv, dtype=np.float64)
        sel = np.nonzero(on_head)[0]
        if not len(sel):
            return out
        u = out[sel]
        r = np.linalg.norm(u - self.centre, axis=1) / self.radius
        t = np.clip((OUTER - r) / (OUTER - INNER), 0.0, 1.0)
        a = t * t * (3 - 2 * t)
        near = a > 0
        target = u.copy()
        target[near], _ = project(self.move(np.asarray(points)[sel][near]), self.camera)
        out[sel] = u + a[:, None] * (target - u)
        return out

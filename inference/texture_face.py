"""The face in its place: the photo's eyes, nose and mouth are sampled onto the head's own eyes, nose and mouth.

The fitted head never sits exactly where the photo's head is (a few pixels of position, a few degrees of turn or tilt,
a face shaped a little differently), and projecting the photo straight onto it doubles the face: the photo's eyes
beside the head's own. The head's facial points (nose tip, inner and outer eye corners, mouth corners; Anny template
vertices, see ``ANNY_FACE_VERTICES``) are projected through the photo camera in the fitted pose and matched to the
same BlazePose face landmarks (0–6, 9, 10). A weighted 2-D affine map, pulled towards a similarity
(``SIMILARITY_PULL``), takes each projected head point to where the photo shows that feature; head texels sample the
photo through it, fully over the eyes, nose and mouth and fading out towards the head's outline (``INNER``/``OUTER``
× the size of the facial points' box, from their centre), so the hair and the neck still meet the rest of the head
without a seam.

The map is only used when it can be trusted: at least ``MIN_POINTS`` landmarks visible (BlazePose visibility
≥ ``MIN_VISIBILITY``) whose head points face the camera, and a correction under ``MAX_SHIFT`` of the face's size
(larger ones mean the landmarks are not of a face the camera sees, e.g. a person seen from behind).
"""

from dataclasses import dataclass

import numpy as np

from .camera import project

# BlazePose landmark → Anny template vertices whose mean is that feature (found on the MakeHuman base mesh's own
# segmentation: the nose's front-most vertex, the extreme ends of the eyelid openings and of the lips' parting line;
# tests/pure/test_builtin_texture.py re-derives them from the anny package's segmentation map)
ANNY_FACE_VERTICES = {
    0: (297,),            # nose
    1: (7780,),           # left eye, inner corner
    2: (7780, 7766),      # left eye (centre)
    3: (7766,),           # left eye, outer corner
    4: (1104,),           # right eye, inner corner
    5: (1104, 1090),      # right eye (centre)
    6: (1090,),           # right eye, outer corner
    9: (7271,),           # mouth, left corner
    10: (544,),           # mouth, right corner
}
MIN_VISIBILITY = 0.5
MIN_POINTS = 5
MAX_SHIFT = 0.35         # largest correction, fraction of the face's size (eyes to mouth)
SIMILARITY_PULL = 0.5    # 0: free affine map, 1: similarity only
INNER, OUTER = 0.6, 1.0  # full correction inside INNER × the face's size from its centre, none beyond OUTER ×


def face_points(verts):
    """(L, 3) positions of the head's facial points on a mesh with Anny's topology, and their BlazePose indices."""
    ids = np.array(sorted(ANNY_FACE_VERTICES))
    pts = np.stack([np.asarray(verts)[list(ANNY_FACE_VERTICES[i])].mean(axis=0) for i in ids])
    return pts, ids


@dataclass
class FaceLandmarks:
    """What the face alignment needs: the photo's landmarks and the head's own points in the photo pose."""
    photo_px: np.ndarray     # (33, 2) BlazePose landmarks, photo pixels
    visibility: np.ndarray   # (33,)
    head_points: np.ndarray  # (L, 3) the head's facial points, camera frame
    landmark_ids: np.ndarray  # (L,) their BlazePose indices


def _fit_affine(src, dst, w, pull):
    """2×3 affine map src → dst (weighted least squares), blended with the best similarity by ``pull``."""
    sw = w / w.sum()
    ms, md = sw @ src, sw @ dst
    a, b = src - ms, dst - md
    # similarity (Umeyama in 2-D, with reflection excluded)
    C = (b * sw[:, None]).T @ a
    U, S, Vt = np.linalg.svd(C)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = U @ D @ Vt
    var = float(sw @ (a ** 2).sum(1))
    s = float(np.trace(np.diag(S) @ D) / max(var, 1e-12))
    M_sim = s * R
    # affine
    A = (a * sw[:, None]).T @ a
    M_aff = np.linalg.solve(A + 1e-9 * np.eye(2), (a * sw[:, None]).T @ b).T
    M = pull * M_sim + (1 - pull) * M_aff
    return np.concatenate([M, (md - M @ ms)[:, None]], axis=1)


class FaceWarp:
    """Where head texels sample the photo (see the module docstring). ``active`` is False when not trusted."""

    def __init__(self, face, camera, visible_fn=None):
        self.active = False
        self.numbers = {}
        if face is None:
            return
        ids = np.asarray(face.landmark_ids)
        P, _ = project(face.head_points, camera)
        Q = np.asarray(face.photo_px, dtype=np.float64)[ids]
        w = np.asarray(face.visibility, dtype=np.float64)[ids]
        ok = w >= MIN_VISIBILITY
        if visible_fn is not None:
            ok &= visible_fn(face.head_points)
        self.numbers["face_points"] = int(ok.sum())
        if ok.sum() < MIN_POINTS:
            return
        P, Q, w = P[ok], Q[ok], w[ok]
        size = max(np.linalg.norm(P.max(0) - P.min(0)), 1.0)
        M = _fit_affine(P, Q, w, SIMILARITY_PULL)
        mapped = P @ M[:, :2].T + M[:, 2]
        shift = np.linalg.norm(mapped - P, axis=1).max() / size
        self.numbers.update(face_shift=float(shift),
                            face_residual_px=float(np.sqrt(np.average(np.sum((mapped - Q) ** 2, 1), weights=w))),
                            face_error_before_px=float(np.sqrt(np.average(np.sum((P - Q) ** 2, 1), weights=w))))
        if shift > MAX_SHIFT:
            return
        self.M = M
        self.centre = np.average(P, axis=0, weights=w)
        self.radius = size
        self.active = True

    def __call__(self, uv, on_head):
        """Photo pixels at which the surface points projecting to ``uv`` (N, 2) take their colour; ``on_head``
        (N,) bool selects the head's points (the others keep ``uv``)."""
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
        target = u @ self.M[:, :2].T + self.M[:, 2]
        out[sel] = u + a[:, None] * (target - u)
        return out

"""The face shapes authored once on the Anny topology (``assets/face/face_shapes.npz``, built by
``tools/build_face_shapes.py`` from the MPFB2 default rig's face bones and weights; provenance in
``assets/face/PROVENANCE.json``).

Shape names: ``jawOpen``, ``eyeBlinkLeft`` and ``eyeBlinkRight`` (ARKit's names: "Left" is the character's own
left, +X in the body frame) and the 15 Oculus visemes as ``viseme_<name>`` (sil, PP, FF, TH, DD, kk, CH, SS, nn,
RR, aa, E, ih, oh, ou; the names lip-sync tools look for). Offsets are metres in the body frame, on the template.
"""

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ...errors import AssetError

VISEMES = ("sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou")
ARKIT = ("jawOpen", "eyeBlinkLeft", "eyeBlinkRight")
SHAPE_NAMES = ARKIT + tuple(f"viseme_{v}" for v in VISEMES)


class FaceShapes(NamedTuple):
    names: tuple            # S shape names, SHAPE_NAMES order
    vertex: np.ndarray      # (N,) Anny model vertices that any shape moves
    delta: np.ndarray       # (S, N, 3) offsets, metres, body frame, on the Anny template
    jaw_share: np.ndarray   # (V,) the jaw's share of each model vertex's head weight
    jaw_head: np.ndarray    # (3,) the jaw bone's head and tail on the template
    jaw_tail: np.ndarray
    landmarks: dict         # measurement vertices: lip_upper/lip_lower, lid_upper_L/lid_lower_L, …_R
    upper_lid_weight: np.ndarray  # (2, V) the MPFB2 upper-lid bones' weights, left then right

    def dense(self, n_verts):
        """(S, V, 3) offsets over all ``n_verts`` model vertices."""
        out = np.zeros((len(self.names), n_verts, 3))
        out[:, self.vertex] = self.delta
        return out


@lru_cache(maxsize=1)
def load_face_shapes(path=None):
    """The shipped face shapes (checksum verified)."""
    if path is None:
        from ...asset_files import verified_path

        path = verified_path("face", "face_shapes.npz")
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except Exception as err:  # a damaged archive raises zipfile/ValueError/KeyError/...
        raise AssetError(f"Built-in face shapes unreadable ({type(err).__name__}: {err}). Reinstall the extension.") from None
    names = tuple(str(n) for n in d["names"])
    if int(np.asarray(d["format"]).reshape(-1)[0]) != 1 or names != SHAPE_NAMES:
        raise AssetError("Built-in face shapes have an unknown format. Reinstall the extension.")
    return FaceShapes(names, d["vertex"].astype(np.int64), d["delta"].astype(np.float64),
                      d["jaw_share"].astype(np.float64), d["jaw_head"], d["jaw_tail"],
                      {str(k): int(v) for k, v in zip(d["landmark_names"], d["landmark_vertex"])},
                      d["upper_lid_weight"].astype(np.float64))

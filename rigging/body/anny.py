"""The Anny body model (built-in path) in numpy, loaded from the shipped ``assets/anny/`` archives.

Anny (NAVER, Apache-2.0 code, CC0 MakeHuman assets) is the MakeHuman base mesh with phenotype blend shapes
interpolated over gender, age, muscle, weight, height and proportions, and the MPFB2 default skeleton pruned to
104 bones. ``tools/build_anny.py`` converts the ``anny==0.6.2`` data; ``tests/pure/test_anny_parity.py`` proves this
forward against the package's own.

Frame: metres, Y up, the body facing +Z (the MakeHuman frame, which is also SMPL's). The ``anny`` package itself
works in Blender's frame (Z up, facing -Y): ``p_anny = ANNY_FROM_OURS @ p_ours``.

Maths (facts of anny 0.6.2, configuration ``rig="anny"``, ``phenotype_blendshapes="original"``):
- Each phenotype value is clamped to its anchor range and turned into linear-interpolation weights over its
  anchors (age: newborn, baby, child, young, old at -1/3, 0, 1/3, 2/3, 1; the others evenly over [0, 1]); a
  blend shape's coefficient is the product of the weights of the variations it combines. Race mixes, cup size
  and firmness stay at the package's defaults (equal races, 0.5).
- Rest vertices, bone heads and the bone-orientation cross-covariances are linear in those coefficients; each
  bone's rest frame ``R_c`` is the nearest rotation to its covariance (special Procrustes).
- Skinning is linear blend skinning about the bone heads.

Pose conventions: :meth:`AnnyModel.forward` follows :class:`BodyModel` (local rotations in world-aligned axes
about each joint, identity = rest pose, the same as SMPL). :meth:`AnnyModel.from_anny_pose` converts the
package's own ``local-bone`` / ``local-ref`` pose parameters (where identity is Anny's *reference* pose) to that.
"""

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ...errors import AssetError, InputError
from ...geometry.align import nearest_rotation
from . import skinning
from .model import BodyModel

# anny's frame from ours: rotate +90 degrees about X (Y up, facing +Z  ->  Z up, facing -Y).
ANNY_FROM_OURS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

PHENOTYPES = ("gender", "age", "muscle", "weight", "height", "proportions")
DEFAULT_PHENOTYPE = 0.5

COCO17 = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
          "right_knee", "left_ankle", "right_ankle")

_VARIATIONS = {
    "race": ["african", "asian", "caucasian"],
    "gender": ["male", "female"],
    "age": ["newborn", "baby", "child", "young", "old"],
    "muscle": ["minmuscle", "averagemuscle", "maxmuscle"],
    "weight": ["minweight", "averageweight", "maxweight"],
    "height": ["minheight", "maxheight"],
    "proportions": ["idealproportions", "uncommonproportions"],
    "cupsize": ["mincup", "averagecup", "maxcup"],
    "firmness": ["minfirmness", "averagefirmness", "maxfirmness"],
}


def _anchors(name):
    n = len(_VARIATIONS[name])
    return np.linspace(-1.0 / 3.0, 1.0, n) if name == "age" else np.linspace(0.0, 1.0, n)


def interpolation_weights(values, anchors):
    """Linear-interpolation weights (B×n) of ``values`` (B,) over increasing ``anchors`` (n,), clamped."""
    v = np.clip(np.asarray(values, dtype=np.float64), anchors[0], anchors[-1])
    idx = np.clip(np.searchsorted(anchors, v, side="left"), 1, len(anchors) - 1)
    alpha = (v - anchors[idx - 1]) / (anchors[idx] - anchors[idx - 1])
    w = np.zeros(v.shape + (len(anchors),))
    rows = np.arange(v.size)
    w.reshape(-1, len(anchors))[rows, (idx - 1).ravel()] = (1.0 - alpha).ravel()
    w.reshape(-1, len(anchors))[rows, idx.ravel()] += alpha.ravel()
    return w



class SparseBlendShapes(NamedTuple):
    """Anny's blend shapes as sparse entries (entry e moves ``vertex[e]`` by ``delta[e]`` metres, scaled by shape
    ``shape[e]``'s coefficient; entries grouped by shape) and the bone heads' linear tables."""
    vertex: np.ndarray            # (E,) vertex of each entry
    shape: np.ndarray             # (E,) blend shape of each entry (non-decreasing)
    delta: np.ndarray             # (E, 3) offset in metres
    newborn: np.ndarray           # (K,) bool: newborn shapes (scaled differently; see _offsets)
    head_template: np.ndarray     # (J, 3) bone heads of the template
    head_blendshapes: np.ndarray  # (K, J, 3) bone-head offsets per blend shape


class AnnyModel(BodyModel):
    """Anny with shape parameters = the phenotype values (each in [0, 1], default 0.5), in PHENOTYPES order."""

    name = "anny"
    n_shape = len(PHENOTYPES)
    phenotype_names = PHENOTYPES

    def __init__(self, path=None, keypoints_path=None):
        if path is None or keypoints_path is None:
            from ...asset_files import verified_path

            path = path or verified_path("anny", "anny.npz")
            keypoints_path = keypoints_path or verified_path("anny", "anny_coco.npz")
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
            with np.load(keypoints_path, allow_pickle=False) as z:
                k = {n: z[n] for n in z.files}
        except Exception as err:  # a damaged archive raises zipfile/ValueError/KeyError/...
            raise AssetError(f"Built-in Anny asset unreadable ({type(err).__name__}: {err}). Reinstall the extension.") from None
        if int(np.asarray(d["format"]).reshape(-1)[0]) != 1:
            raise AssetError("Built-in Anny asset has an unknown format. Reinstall the extension.")

        self.template = 0.1 * d["template_dm"]
        V = len(self.template)
        self.faces = d["faces"].astype(np.int64)
        self.quads = d["quads"].astype(np.int64)
        self.uvs = d["uvs"].astype(np.float64)
        self.face_uv_index = d["face_uv_index"].astype(np.int64)
        self.quad_uv_index = d["quad_uv_index"].astype(np.int64)
        self.base_vertex_index = d["base_vertex_index"].astype(np.int64)
        self.joint_names = tuple(str(x) for x in d["bone_labels"])
        self.parents = skinning.check_parents(d["bone_parents"])
        self.bone_rolls = d["bone_rolls"]
        J = len(self.parents)
        self.weights = np.zeros((V, J))
        self.weights[d["weight_vertex"], d["weight_bone"].astype(np.int64)] = d["weight_value"]

        # sparse blend shapes: entry e belongs to shape s(e), vertex from the per-shape gaps
        ptr = d["blendshape_ptr"]
        n_bs = len(ptr) - 1
        gaps = d["blendshape_vertex_gap"].astype(np.int64)
        shape_of = np.repeat(np.arange(n_bs), np.diff(ptr))
        csum = np.cumsum(gaps)
        start = np.concatenate([[0], csum[ptr[1:-1] - 1]]) if n_bs > 1 else np.zeros(1, np.int64)
        start = np.where(np.diff(ptr) > 0, start, 0)
        self._bs_vertex = csum - start[shape_of]
        delta = 256 * d["blendshape_delta_high"].astype(np.int64) + d["blendshape_delta_low"].astype(np.int64)
        self._bs_delta = 1e-4 * delta.T.astype(np.float64)            # thousandths of a dm -> metres
        self._bs_shape = shape_of
        self._bs_newborn = d["blendshape_newborn"].astype(bool)
        self._newborn_scale = d["newborn_scale"]
        self.blendshape_labels = tuple(str(x) for x in d["blendshape_labels"])
        variation_labels = [str(x) for x in d["variation_labels"]]
        self._mask = d["blendshape_mask"].astype(bool)
        self._variation_index = {v: i for i, v in enumerate(variation_labels)}

        self._head_template = d["head_template"]
        self._head_bs = d["head_blendshapes"].astype(np.float64)
        self._tail_template = d["tail_template"]
        self._tail_bs = d["tail_blendshapes"].astype(np.float64)
        self._orient_template = d["orientation_template"]
        self._orient_bs = d["orientation_blendshapes"].astype(np.float64)
        self.reference_orientations = d["reference_orientations"]

        labels = [str(x) for x in k["labels"]]
        reg = np.zeros((len(labels), V))
        reg[k["keypoint"].astype(np.int64), k["vertex"]] = k["weight"]
        self.keypoint_labels = tuple(labels)
        self.keypoint_regressor = reg
        self.coco17_regressor = reg[[labels.index(n) for n in COCO17]]

    # ------------------------------------------------------------------ shape
    def sparse_blendshapes(self):
        """The blend-shape data for fast evaluators (``inference.anny_eval``); read-only views."""
        return SparseBlendShapes(self._bs_vertex, self._bs_shape, self._bs_delta, self._bs_newborn,
                                 self._head_template, self._head_bs)

    def zero_shape(self):
        return np.full(self.n_shape, DEFAULT_PHENOTYPE)

    def phenotype_vector(self, **values):
        """Shape vector from keyword phenotypes (unknown names raise InputError)."""
        unknown = set(values) - set(PHENOTYPES)
        if unknown:
            raise InputError(f"Unknown Anny phenotype(s): {sorted(unknown)}; known: {list(PHENOTYPES)}")
        return np.array([float(values.get(n, DEFAULT_PHENOTYPE)) for n in PHENOTYPES])

    def blendshape_coefficients(self, shape):
        """Coefficients (…×K) of the stored blend shapes for phenotype vectors ``shape`` (…×6)."""
        shape = np.asarray(shape, dtype=np.float64)
        batch = shape.shape[:-1]
        s = shape.reshape(-1, self.n_shape)
        B = len(s)
        phen = np.zeros((B, len(self._variation_index)))
        fixed = {"cupsize": DEFAULT_PHENOTYPE, "firmness": DEFAULT_PHENOTYPE}
        for name, variations in _VARIATIONS.items():
            if name == "race":
                w = np.full((B, 3), 1.0 / 3.0)
            else:
                v = s[:, PHENOTYPES.index(name)] if name in PHENOTYPES else np.full(B, fixed[name])
                w = interpolation_weights(v, _anchors(name))
            for i, var in enumerate(variations):
                phen[:, self._variation_index[var]] = w[:, i]
        coeff = np.prod(np.where(self._mask[None], phen[:, None, :], 1.0), axis=-1)
        return coeff.reshape(batch + (coeff.shape[-1],))

    def _offsets(self, coeff):
        """Σ_k coeff_k · blendshape_k over all vertices, for one coefficient vector (K,)."""
        V = len(self.template)
        c = np.where(self._bs_newborn, 0.0, coeff)[self._bs_shape]
        out = np.empty((V, 3))
        nb = np.where(self._bs_newborn, coeff, 0.0)[self._bs_shape]
        for a in range(3):
            plain = np.bincount(self._bs_vertex, weights=c * self._bs_delta[:, a], minlength=V)
            baby = np.bincount(self._bs_vertex, weights=nb * self._bs_delta[:, a], minlength=V)
            out[:, a] = plain + self._newborn_scale[a] * baby
        total_nb = float(np.sum(coeff[self._bs_newborn]))
        out += total_nb * (self._newborn_scale - 1.0) / 3.0 * self.template
        return out

    def rest_state(self, shape):
        """Rest vertices (…×V×3), heads (…×J×3), tails (…×J×3) and bone frames R (…×J×3×3) for ``shape``."""
        coeff = self.blendshape_coefficients(shape)
        batch = coeff.shape[:-1]
        flat = coeff.reshape(-1, coeff.shape[-1])
        verts = np.stack([self.template + self._offsets(c) for c in flat]).reshape(batch + self.template.shape)
        heads = self._head_template + np.einsum("...k,kjc->...jc", coeff, self._head_bs)
        tails = self._tail_template + np.einsum("...k,kjc->...jc", coeff, self._tail_bs)
        M = self._orient_template + np.einsum("...k,kjab->...jab", coeff, self._orient_bs)
        return verts, heads, tails, nearest_rotation(M)

    def shaped(self, shape):
        verts, heads, _, _ = self.rest_state(shape)
        return verts, heads

    # ------------------------------------------------------------------ pose
    def from_anny_pose(self, shape, deltas, parameterization="local-bone"):
        """Rotations and translation for :meth:`forward` from the package's pose parameters.

        ``deltas``: …×J×4×4 homogeneous transforms in anny's frame (Z up), as ``anny.Anny`` takes them with
        ``pose_parameterization`` ``"local-bone"`` or ``"local-ref"`` (only the root's translation is used).
        Returns (rotmats …×J×3×3 in our frame, translation …×3).
        """
        deltas = np.asarray(deltas, dtype=np.float64)
        D = deltas[..., :3, :3]
        C = ANNY_FROM_OURS
        _, heads, _, R = self.rest_state(shape)
        R_a = C @ R                                   # bone frames expressed in anny's world axes
        U_a = C @ self.reference_orientations
        if parameterization == "local-bone":
            D = U_a @ D @ np.swapaxes(U_a, -1, -2)    # the same rotation, in world-aligned axes
            D_root = deltas[..., 0, :3, :3]
        elif parameterization == "local-ref":
            D_root = D[..., 0, :, :]
        else:
            raise ValueError(f"unsupported anny pose parameterization {parameterization!r}")
        A = U_a @ np.swapaxes(R_a, -1, -2)            # rest -> reference orientation of each bone
        A = np.broadcast_to(A, D.shape).copy()
        A[..., 0, :, :] = np.eye(3)
        rot = np.swapaxes(A[..., self.parents, :, :], -1, -2) @ D @ A
        rot[..., 0, :, :] = D_root
        rot = C.T @ rot @ C                           # to our frame
        translation = deltas[..., 0, :3, 3] @ C - heads[..., 0, :]   # C^T d  minus the rest root head
        return rot, translation

    def forward_anny(self, shape, deltas, parameterization="local-bone"):
        """Posed body for anny-style pose parameters (see :meth:`from_anny_pose`)."""
        rot, t = self.from_anny_pose(shape, deltas, parameterization)
        return self.forward(shape, rot, t)

    def keypoints(self, verts, which="coco17"):
        """Keypoints (…×K×3) regressed from (posed) vertices: ``coco17`` or all of the package's COCO set."""
        reg = self.coco17_regressor if which == "coco17" else self.keypoint_regressor
        return np.einsum("kv,...vc->...kc", reg, verts)


@lru_cache(maxsize=1)
def load_anny():
    """The shipped Anny model (checksums verified), loaded once per session."""
    return AnnyModel()

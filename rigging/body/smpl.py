"""SMPL, the learned path's body model, from the user's own official file (never bundled).

Two file forms are read:
- the official pickle (``SMPL_NEUTRAL.pkl``, ``basicModel_neutral_lbs_10_207_0_v1.0.0.pkl`` …), written by
  Python 2 with chumpy objects and a scipy sparse joint regressor. It is read with a restricted unpickler:
  ``chumpy.ch.Ch`` and ``scipy.sparse`` CSC matrices resolve to small stand-ins that keep only their
  arrays, numpy arrays rebuild as usual, and any other global refuses the file before anything runs;
- an ``.npz`` of plain arrays (``tools/convert_smpl.py`` writes it once from the pickle), read without
  pickle at all (``allow_pickle=False``).

Numerics follow the SMPL paper: v = T + S·β + P·(vec(R₁..₂₃) − vec(I)), J = J_regressor · (T + S·β),
then linear blend skinning about the joints (``skinning.py``).
"""

import codecs
import os

import numpy as np

from ...errors import ModelError
from . import skinning
from ...geometry.rotations import rodrigues
from .model import BodyModel
from .safe_pickle import restricted_loads

JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)
PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21])
N_VERTS = 6890
N_JOINTS = 24
N_POSE_BASIS = 9 * (N_JOINTS - 1)  # 207
NPZ_FORMAT = "charphoto-smpl-1"
REQUIRED = ("v_template", "f", "weights", "posedirs", "shapedirs", "J_regressor", "kintree_table")


# --- restricted unpickling of the official file --------------------------------------------------

class _StandIn:
    """Base for the stand-ins: accepts whatever construction the pickle asks for, keeps the state."""

    def __new__(cls, *args, **kwargs):
        return object.__new__(cls)

    def __setstate__(self, state):
        self.state = state


class _ChumpyArray(_StandIn):
    """Stands in for ``chumpy.ch.Ch``: its pickled state is its ``__dict__``, the value lives in 'x'."""


class _SparseMatrix(_StandIn):
    """Stands in for scipy's CSC matrices: their state is a dict with data, indices, indptr, shape."""

    fmt = "csc"


_STAND_INS = (_ChumpyArray, _SparseMatrix)


def _reconstructor(cls, base, state):
    """``copy_reg._reconstructor`` for protocol 0/1 pickles, limited to the stand-ins above."""
    if cls not in _STAND_INS or base is not object or state is not None:
        raise ModelError("The SMPL model file rebuilds an object it has no reason to contain; it was not loaded.")
    return cls.__new__(cls)


def _latin1_encode(text, encoding="latin1"):
    """``_codecs.encode`` as Python 3 protocol-2 pickles use it for bytes (latin-1 only)."""
    if not isinstance(text, str) or encoding.replace("-", "").lower() not in ("latin1", "iso88591"):
        raise ModelError("The SMPL model file holds an unexpected encoding call; it was not loaded.")
    return codecs.encode(text, "latin1")


# The globals the official SMPL pickles name, read off the published code that writes and reads them:
# the SMPL package's smpl_webuser/serialization.py ``save_model`` builds a dict of plain arrays (v_template, J,
# weights, posedirs via np.asarray), kintree_table, f, strings (bs_type, bs_style), the model's J_regressor
# (and J_regressor_prior) as scipy CSC matrices, and ``shapedirs`` as the model holds it, a chumpy array
# (``ready_arguments`` wraps it in ``ch.array``), then ``pickle.dump(..., -1)`` under Python 2: protocol 2.
# SMPLify and smplx read these files with plain ``pickle.load`` (chumpy installed; smplx with
# ``encoding='latin1'``). Protocol 2 writes new-style objects as NEWOBJ of their class plus their state, so:
# (module, name) → (True where the official file itself holds it, what it is)
ALLOWED_GLOBALS = {
    ("chumpy.ch", "Ch"): (True, "shapedirs, a chumpy array; its state is its __dict__ (value in 'x')"),
    ("__builtin__", "set"): (True, "a chumpy array's __dict__ holds its _dirty_vars set"),
    ("scipy.sparse.csc", "csc_matrix"): (True, "J_regressor and J_regressor_prior"),
    ("numpy.core.multiarray", "_reconstruct"): (True, "every numpy array (ndarray.__reduce__)"),
    ("numpy", "ndarray"): (True, "every numpy array"),
    ("numpy", "dtype"): (True, "every numpy array's dtype"),
    # The same objects written another way, still data only: numpy scalars, protocol 0/1 (Python 2's default
    # protocol; new-style objects then go through copy_reg._reconstructor(cls, object, None)), and the Python 3
    # spellings of every name above for a file re-saved by Python 3 (numpy 2 moved numpy.core to numpy._core,
    # scipy 1.8 moved csc to scipy.sparse._csc; Python 3 protocol-2 pickles write bytes via _codecs.encode).
    ("numpy.core.multiarray", "scalar"): (False, "a numpy scalar"),
    ("numpy._core.multiarray", "scalar"): (False, "a numpy scalar (numpy 2)"),
    ("numpy._core.multiarray", "_reconstruct"): (False, "numpy arrays (numpy 2)"),
    ("copy_reg", "_reconstructor"): (False, "protocol 0/1 objects (Python 2)"),
    ("copyreg", "_reconstructor"): (False, "protocol 0/1 objects (Python 3)"),
    ("__builtin__", "object"): (False, "the base named by _reconstructor (Python 2)"),
    ("builtins", "object"): (False, "the base named by _reconstructor (Python 3)"),
    ("builtins", "set"): (False, "chumpy's _dirty_vars (Python 3)"),
    ("scipy.sparse._csc", "csc_matrix"): (False, "J_regressor (scipy >= 1.8)"),
    ("_codecs", "encode"): (False, "bytes in Python 3 protocol-2 pickles (latin-1 only)"),
}
OFFICIAL_GLOBALS = {key: why for key, (official, why) in ALLOWED_GLOBALS.items() if official}
VARIANT_GLOBALS = {key: why for key, (official, why) in ALLOWED_GLOBALS.items() if not official}


def _allowed_globals():
    """What each documented global resolves to: stand-ins for chumpy and scipy, numpy's own rebuilders."""
    try:  # numpy ≥ 2 (numpy.core is a deprecated alias there)
        from numpy._core import multiarray
    except ImportError:
        from numpy.core import multiarray

    resolve = {"Ch": _ChumpyArray, "csc_matrix": _SparseMatrix, "_reconstructor": _reconstructor,
               "object": object, "set": set, "encode": _latin1_encode, "ndarray": np.ndarray, "dtype": np.dtype,
               "_reconstruct": multiarray._reconstruct, "scalar": multiarray.scalar}
    return {key: resolve[key[1]] for key in ALLOWED_GLOBALS}


def _plain(value, depth=0):
    """Turn stand-ins into plain numpy arrays (dense), recursively; leave everything else as it is."""
    if depth > 8:
        raise ModelError("The SMPL model file nests its arrays too deeply; it is not an SMPL model.")
    if isinstance(value, _ChumpyArray):
        state = getattr(value, "state", None)
        if not isinstance(state, dict) or "x" not in state:
            raise ModelError("The SMPL model file holds a chumpy object without data; it is not an SMPL model.")
        return np.asarray(_plain(state["x"], depth + 1))
    if isinstance(value, _SparseMatrix):
        state = getattr(value, "state", None)
        try:
            data, indices, indptr = (np.asarray(_plain(state[k], depth + 1)) for k in ("data", "indices", "indptr"))
            shape = tuple(int(s) for s in state.get("_shape", state.get("shape")))
        except (TypeError, KeyError, AttributeError):
            raise ModelError("The SMPL model file holds a damaged sparse matrix; it was not loaded.") from None
        return _dense_from_compressed(data, indices, indptr, shape, value.fmt)
    return value


def _dense_from_compressed(data, indices, indptr, shape, fmt):
    n_major = shape[1] if fmt == "csc" else shape[0]
    if len(indptr) != n_major + 1 or indptr[-1] > len(data) or len(indices) < indptr[-1]:
        raise ModelError("The SMPL model file holds a damaged sparse matrix; it was not loaded.")
    major = np.repeat(np.arange(n_major), np.diff(indptr))
    minor = indices[: indptr[-1]].astype(np.int64)
    dense = np.zeros(shape, dtype=np.float64)
    if fmt == "csc":
        np.add.at(dense, (minor, major), data[: indptr[-1]])
    else:
        np.add.at(dense, (major, minor), data[: indptr[-1]])
    return dense


def read_pickle(path):
    """The official SMPL pickle as a dict of plain values (arrays dense), through the restricted unpickler."""
    with open(path, "rb") as fh:
        raw = fh.read()
    obj = restricted_loads(raw, _allowed_globals(), what="SMPL model file", encoding="latin1")
    if not isinstance(obj, dict):
        raise ModelError(f"{os.path.basename(path)} is not an SMPL model (it holds a {type(obj).__name__}, not a dict).")
    return {str(k): _plain(v) for k, v in obj.items()}


def read_npz(path):
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as err:  # object arrays need pickle: refused
        raise ModelError(f"{os.path.basename(path)} holds Python objects, not plain arrays; it was not loaded ({err}).") from None
    except Exception as err:
        raise ModelError(f"{os.path.basename(path)} is not a readable .npz file ({type(err).__name__}: {err}).") from None


def read_model_file(path):
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ModelError(f"The SMPL model file {path} does not exist.")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head.startswith(b"PK"):  # .npz is a zip
        return read_npz(path)
    return read_pickle(path)


# --- validation ---------------------------------------------------------------------------------

def _n_rows(data, key):
    try:
        return int(np.shape(data[key])[0])
    except (KeyError, IndexError, TypeError):
        return None


def check_family(data, name="The file"):
    """Raise ModelError unless ``data`` (dict of arrays) is an SMPL body model with 6890 vertices, 24 joints."""
    n_verts = _n_rows(data, "v_template")
    joint_counts = {c for c in (_n_rows(data, "J_regressor"), _n_rows(data, "J"),
                                np.shape(data["weights"])[1] if "weights" in data and np.ndim(data["weights"]) == 2 else None,
                                np.shape(data["kintree_table"])[1] if "kintree_table" in data and np.ndim(data["kintree_table"]) == 2 else None)
                    if c is not None}
    hand_keys = any(k.startswith("hands_") for k in data)
    pick = "Choose the SMPL body model file (e.g. SMPL_NEUTRAL.pkl or basicModel_neutral_lbs_10_207_0_v1.0.0.pkl)."
    if n_verts == 10475 or 55 in joint_counts or (hand_keys and n_verts not in (None, N_VERTS)):
        raise ModelError(f"{name} is an SMPL-X model (10475 vertices, 55 joints), not SMPL. {pick}")
    if n_verts == N_VERTS and (52 in joint_counts or hand_keys):
        raise ModelError(f"{name} is an SMPL-H model (SMPL with hand joints, 52 joints), not SMPL. {pick}")
    if n_verts == 778:
        raise ModelError(f"{name} is a MANO hand model, not SMPL. {pick}")
    missing = [k for k in REQUIRED if k not in data]
    if n_verts is None or missing:
        raise ModelError(f"{name} is not an SMPL model (missing {', '.join(missing) or 'v_template'}). {pick}")
    if n_verts != N_VERTS or joint_counts != {N_JOINTS}:
        raise ModelError(f"{name} is not an SMPL model ({n_verts} vertices, joints {sorted(joint_counts)}; "
                         f"SMPL has {N_VERTS} and {N_JOINTS}). {pick}")
    expect = {"v_template": (N_VERTS, 3), "weights": (N_VERTS, N_JOINTS), "posedirs": (N_VERTS, 3, N_POSE_BASIS),
              "J_regressor": (N_JOINTS, N_VERTS), "kintree_table": (2, N_JOINTS)}
    for key, shape in expect.items():
        if np.shape(data[key]) != shape:
            raise ModelError(f"{name} is not a usable SMPL model: {key} has shape {np.shape(data[key])}, expected {shape}.")
    sd = np.shape(data["shapedirs"])
    if len(sd) != 3 or sd[:2] != (N_VERTS, 3) or sd[2] < 1:
        raise ModelError(f"{name} is not a usable SMPL model: shapedirs has shape {sd}.")
    f = np.asarray(data["f"])
    if f.ndim != 2 or f.shape[1] != 3 or f.size == 0 or f.min() < 0 or f.max() >= N_VERTS:
        raise ModelError(f"{name} is not a usable SMPL model: its faces are damaged.")
    for key in ("v_template", "weights", "posedirs", "shapedirs", "J_regressor"):
        if not np.all(np.isfinite(np.asarray(data[key], dtype=np.float64))):
            raise ModelError(f"{name} is not a usable SMPL model: {key} holds NaN or infinite values (the file is "
                             "damaged).")


# --- the model ----------------------------------------------------------------------------------

class SMPLModel(BodyModel):
    """SMPL with ``n_shape`` shape components (10 by default), 207 pose blend shapes, 24 joints."""

    name = "smpl"
    joint_names = JOINT_NAMES
    # shoulder and elbow joints of each arm (used to build A-/T-pose rest poses)
    arm_joints = {"left": (16, 18), "right": (17, 19)}

    def __init__(self, data, source=None, n_shape=10):
        check_family(data, os.path.basename(source) if source else "The SMPL model")
        self.source = source
        self.v_template = np.asarray(data["v_template"], dtype=np.float64)
        self.faces = np.asarray(data["f"]).astype(np.int32)
        self.weights = np.asarray(data["weights"], dtype=np.float64)
        self.posedirs = np.asarray(data["posedirs"], dtype=np.float64)
        shapedirs = np.asarray(data["shapedirs"], dtype=np.float64)
        self.n_shape = int(min(n_shape, shapedirs.shape[2]))
        self.shapedirs = np.ascontiguousarray(shapedirs[:, :, : self.n_shape])
        self.J_regressor = np.asarray(data["J_regressor"], dtype=np.float64)
        kin = np.asarray(data["kintree_table"]).astype(np.int64)
        parents = kin[0].copy()
        parents[0] = -1  # the official files store 2**32-1 for the root
        if not np.array_equal(parents, PARENTS):
            raise ModelError("The SMPL model file has an unexpected joint tree; it is not a standard SMPL model.")
        self.parents = skinning.check_parents(parents)
        self._posedirs_flat = self.posedirs.reshape(-1, N_POSE_BASIS)

    @classmethod
    def load(cls, path, n_shape=10):
        """Read the official pickle or a converted ``.npz``; ModelError for anything else."""
        data = read_model_file(path)
        return cls(data, source=os.fspath(path), n_shape=n_shape)

    def to_arrays(self):
        """Plain arrays for ``tools/convert_smpl.py`` (what ``load`` reads back from an .npz)."""
        kin = np.stack([self.parents, np.arange(N_JOINTS)]).astype(np.int64)
        return {"format": np.array(NPZ_FORMAT), "v_template": self.v_template, "f": self.faces.astype(np.uint32),
                "weights": self.weights, "posedirs": self.posedirs, "shapedirs": self.shapedirs,
                "J_regressor": self.J_regressor, "kintree_table": kin}

    def shaped(self, shape):
        beta = np.zeros(self.n_shape) if shape is None else np.asarray(shape, dtype=np.float64)
        if beta.shape[-1] > self.n_shape:
            raise ModelError(f"SMPL takes at most {self.n_shape} shape parameters, got {beta.shape[-1]}.")
        beta = np.pad(beta, [(0, 0)] * (beta.ndim - 1) + [(0, self.n_shape - beta.shape[-1])])
        verts = self.v_template + np.einsum("vck,...k->...vc", self.shapedirs, beta)
        joints = np.einsum("jv,...vc->...jc", self.J_regressor, verts)
        return verts, joints

    def pose_offsets(self, rotmats):
        rotmats = np.asarray(rotmats, dtype=np.float64)
        feat = (rotmats[..., 1:, :, :] - np.eye(3)).reshape(rotmats.shape[:-3] + (N_POSE_BASIS,))
        return (feat @ self._posedirs_flat.T).reshape(rotmats.shape[:-3] + (N_VERTS, 3))

    def forward_axis_angle(self, betas, pose, translation=None):
        """``pose``: …×72 (or …×24×3) axis-angle as HMR/SPIN output it."""
        aa = np.asarray(pose, dtype=np.float64)
        if aa.shape[-1] == 3 * N_JOINTS:
            aa = aa.reshape(aa.shape[:-1] + (N_JOINTS, 3))
        return self.forward(betas, rodrigues(aa), translation)

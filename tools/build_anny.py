"""Build the shipped Anny body-model assets (``assets/anny/``) from the pinned ``anny==0.6.2`` wheel.

Run:  .venv/bin/python tools/build_anny.py [--wheel PATH] [--out assets/anny] [--check]

The wheel is read as a zip file (it is never installed or imported, and torch is never imported):
- the MakeHuman base mesh ``mpfb2/3dobjs/base.obj`` (vertices in decimetres, Y up, facing +Z; UVs; groups),
- the phenotype ("macrodetails" and breast) targets ``mpfb2/targets/**.target.gz`` (sparse vertex offsets in
  decimetres, written with three decimals, so they are stored losslessly as int16 thousandths),
- the default MPFB2 rig and its skin weights (``mpfb2/rigs/standard/{rig,weights}.default.json``),
- ``cached/anny.pth`` (bone heads, their blend shapes and the bone-orientation covariances of the "anny" rig) and
  ``keypoints/coco.pth`` (the COCO keypoint regressor), both torch zip archives decoded by a restricted unpickler
  that admits only the tensor-rebuild globals.

The processing follows the configuration ``anny.Anny(rig="anny", topology="anny", local_changes="none",
phenotype_blendshapes="original")``: eyes and tongue kept, the package's small nudity edit of the mesh, unattached
(helper) vertices removed, the "anny" rig's pruned bone set (tongue, breast, facial-expression and zero-weight
bones removed; their weights folded into the nearest kept ancestor). ``tests/pure/test_anny_parity.py`` proves the
result against the package's own torch forward.

Everything is written in the MakeHuman frame scaled to metres: Y up, the body facing +Z (the core's convention).
The archives are byte-reproducible (fixed member order, fixed zip timestamps); ``--check`` rebuilds into a
temporary folder and compares.
"""

import argparse
import gzip
import hashlib
import io
import json
import os
import subprocess
import sys
import tempfile
import zipfile
from collections import OrderedDict

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)


def _package_alias():
    """Import the repo as the package ``character_from_photo`` without running its bpy-needing __init__."""
    core_package.install()

VERSION = "0.6.2"
WHEEL_NAME = f"anny-{VERSION}-py3-none-any.whl"
WHEEL_SHA256 = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2"
LICENCE = "CC0-1.0 (MakeHuman assets) / Apache-2.0 (code)"


def _source_licence(src):
    """Which licence covers the part of an output that came from ``src`` (anny's own statement: its code
    and cached data are Apache-2.0, the MPFB2/MakeHuman assets under data/mpfb2 are CC0)."""
    return "CC0-1.0 (MPFB2 / MakeHuman asset)" if "/mpfb2/" in src else "Apache-2.0 (anny package data, NAVER)"
DATA = "anny/data/"

# Phenotype variations, in the package's order (anny/models/model_data.py, PHENOTYPE_VARIATIONS).
VARIATIONS = OrderedDict(
    race=["african", "asian", "caucasian"],
    gender=["male", "female"],
    age=["newborn", "baby", "child", "young", "old"],
    muscle=["minmuscle", "averagemuscle", "maxmuscle"],
    weight=["minweight", "averageweight", "maxweight"],
    height=["minheight", "maxheight"],
    proportions=["idealproportions", "uncommonproportions"],
    cupsize=["mincup", "averagecup", "maxcup"],
    firmness=["minfirmness", "averagefirmness", "maxfirmness"],
)

# Bones the "anny" rig drops from the default MPFB2 rig (modifiers notongue, nobreasts, nofacialexpression, pruned).
TONGUE = {"tongue00", "tongue01", "tongue02", "tongue03", "tongue04"} | {
    f"tongue0{i}.{s}" for i in (5, 6, 7) for s in "LR"}
BREASTS = {"breast.L", "breast.R"}
FACIAL = {
    "jaw", "special04", "oris02", "oris01", "oris06.L", "oris07.L", "oris06.R", "oris07.R", "levator02.L",
    "levator03.L", "levator04.L", "levator05.L", "levator02.R", "levator03.R", "levator04.R", "levator05.R",
    "special01", "oris04.L", "oris03.L", "oris04.R", "oris03.R", "oris06", "oris05", "special03", "levator06.L",
    "levator06.R", "special06.L", "special05.L", "orbicularis03.L", "orbicularis04.L", "special06.R", "special05.R",
    "orbicularis03.R", "orbicularis04.R", "temporalis01.L", "oculi02.L", "oculi01.L", "temporalis01.R", "oculi02.R",
    "oculi01.R", "temporalis02.L", "risorius02.L", "risorius03.L", "temporalis02.R", "risorius02.R", "risorius03.R",
}
ZERO_WEIGHT = {
    "oris02", "oris06.L", "oris06.R", "levator02.L", "levator03.L", "levator04.L", "levator02.R", "levator03.R",
    "levator04.R", "special01", "oris04.L", "oris04.R", "oris06", "special03", "special06.L", "special06.R",
    "temporalis01.L", "oculi02.L", "temporalis01.R", "oculi02.R", "temporalis02.L", "risorius02.L",
    "temporalis02.R", "risorius02.R",
}
BONES_REMOVED = TONGUE | BREASTS | FACIAL | ZERO_WEIGHT

# The package's nudity edit: faces touching these vertices are dropped and the holes capped by these quads.
EDIT_DISCARD = list(range(1778, 1794)) + list(range(8450, 8466))
EDIT_CAPS = [
    [8437, 8438, 8439, 8440], [8436, 8437, 8440, 8441], [8435, 8436, 8441, 8442], [8434, 8435, 8442, 8443],
    [8449, 8434, 8443, 8444], [8448, 8449, 8444, 8445], [8447, 8448, 8445, 8446],
    [1762, 1771, 1770, 1763], [1763, 1770, 1769, 1764], [1764, 1769, 1768, 1765], [1765, 1768, 1767, 1766],
    [1762, 1777, 1772, 1771], [1777, 1776, 1773, 1772], [1776, 1775, 1774, 1773],
]
# Newborn targets are the baby ones scaled (per axis, MakeHuman frame: x, y=up, z) plus a template term.
NEWBORN_SCALE = [0.922, 0.75, 0.922]

COCO17 = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
          "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
          "right_knee", "left_ankle", "right_ankle"]


# ----------------------------------------------------------------------------------------------------------------
# torch .pth archives without torch

class _Storage:
    def __init__(self, dtype):
        self.dtype = np.dtype(dtype)


_STORAGES = {
    "FloatStorage": "<f4", "DoubleStorage": "<f8", "HalfStorage": "<f2", "LongStorage": "<i8",
    "IntStorage": "<i4", "ShortStorage": "<i2", "CharStorage": "i1", "ByteStorage": "u1", "BoolStorage": "?",
}


def _rebuild_tensor(storage, offset, size, stride, requires_grad=False, hooks=None, metadata=None):
    size, stride = tuple(size), tuple(stride)
    if not size:
        return storage[offset].copy()
    need = offset + sum((s - 1) * st for s, st in zip(size, stride)) + 1
    if min(size) == 0:
        return np.zeros(size, storage.dtype)
    if need > storage.size or min(stride) < 0:
        raise ValueError("tensor view outside its storage")
    return np.lib.stride_tricks.as_strided(
        storage[offset:], shape=size, strides=[st * storage.itemsize for st in stride]).copy()


def read_pth(data, what="torch archive"):
    """Decode a torch zip archive (bytes) into numpy arrays, admitting only tensor-rebuild globals."""
    _package_alias()
    from character_from_photo.rigging.body.safe_pickle import RestrictedUnpickler
    from character_from_photo.errors import ModelError

    allowed = {("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor, ("collections", "OrderedDict"): OrderedDict}
    allowed.update({("torch", name): _Storage(dt) for name, dt in _STORAGES.items()})
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise ModelError(f"The {what} is not a torch zip archive.") from None
    pkl = [n for n in zf.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
    if len(pkl) != 1:
        raise ModelError(f"The {what} has no single data.pkl.")
    prefix = pkl[0][: -len("data.pkl")]
    byteorder = prefix + "byteorder"
    if byteorder in zf.namelist() and zf.read(byteorder).strip() != b"little":
        raise ModelError(f"The {what} is not little-endian.")
    cache = {}

    class _PthUnpickler(RestrictedUnpickler):
        def persistent_load(self, pid):
            if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage" and isinstance(pid[1], _Storage)):
                raise ModelError(f"The {what} holds an unexpected persistent reference; it was not loaded.")
            _, kind, key, _location, numel = pid
            if key not in cache:
                raw = zf.read(f"{prefix}data/{key}")
                arr = np.frombuffer(raw, dtype=kind.dtype)
                if arr.size < numel:
                    raise ModelError(f"The {what} has a truncated storage.")
                cache[key] = arr[:numel]
            return cache[key]

    try:
        return _PthUnpickler(io.BytesIO(zf.read(pkl[0])), allowed, what).load()
    except ModelError:
        raise
    except Exception as err:
        raise ModelError(f"The {what} is not readable ({type(err).__name__}: {err}).") from None


# ----------------------------------------------------------------------------------------------------------------
# reproducible npz

def write_npz(path, arrays):
    """np.savez-compatible archive with fixed order and timestamps (byte-reproducible)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue(), compresslevel=9)
    with open(path, "wb") as f:
        f.write(buf.getvalue())


def sha256_bytes(data):
    return hashlib.sha256(data).hexdigest()


# ----------------------------------------------------------------------------------------------------------------
# reading the wheel

def find_wheel(explicit=None):
    candidates = [explicit] if explicit else [
        os.path.expanduser(f"~/.cache/charphoto/wheels/{WHEEL_NAME}"), os.path.join(ROOT, "build", "wheels", WHEEL_NAME)]
    for c in candidates:
        if c and os.path.isfile(c):
            return c
    if explicit:
        sys.exit(f"wheel not found: {explicit}")
    dest = os.path.join(ROOT, "build", "wheels")
    os.makedirs(dest, exist_ok=True)
    subprocess.check_call([sys.executable, "-m", "pip", "download", f"anny=={VERSION}", "--no-deps",
                           "--only-binary=:all:", "-d", dest])
    return os.path.join(dest, WHEEL_NAME)


def parse_obj(text):
    verts, uvs, groups = [], [], OrderedDict()
    cur = None
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("vt "):
            uvs.append([float(x) for x in line.split()[1:3]])
        elif line.startswith("g "):
            cur = groups.setdefault(line.split()[1], ([], []))
        elif line.startswith("o ") and verts:
            break
        elif line.startswith("f "):
            fv, ft = [], []
            for tok in line.split()[1:]:
                parts = tok.split("/")
                fv.append(int(parts[0]) - 1)
                ft.append(int(parts[1]) - 1)
            cur[0].append(fv)
            cur[1].append(ft)
    return np.array(verts, np.float64), np.array(uvs, np.float64), groups


def parse_target(raw, n_verts):
    """Sparse target: (indices, int16 thousandths of a decimetre × 3), checking the encoding is lossless."""
    text = gzip.decompress(raw).decode()
    rows = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2) if text.strip() else np.zeros((0, 4))
    if rows.size == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int16)
    idx = rows[:, 0].astype(np.int64)
    q = np.round(rows[:, 1:4] * 1000.0)
    if np.abs(q / 1000.0 - rows[:, 1:4]).max() > 1e-9 or np.abs(q).max() > 32767 or idx.max() >= n_verts:
        raise SystemExit("a target does not fit the int16 thousandths encoding; widen it")
    return idx, q.astype(np.int16)


def blendshape_list(names):
    """(label, archive path, derived_from_baby) in the package's stacking order."""
    V = VARIATIONS
    md = DATA + "mpfb2/targets/macrodetails/"
    out = []

    def age_file(a):
        return "baby" if a == "newborn" else a

    for g in V["gender"]:
        for a in V["age"]:
            for m in V["muscle"]:
                for w in V["weight"]:
                    out.append((f"universal:{g}-{a}-{m}-{w}", f"{md}universal-{g}-{age_file(a)}-{m}-{w}.target.gz", a == "newborn"))
    for r in V["race"]:
        for g in V["gender"]:
            for a in V["age"]:
                out.append((f"race:{r}-{g}-{a}", f"{md}{r}-{g}-{age_file(a)}.target.gz", a == "newborn"))
    for g in V["gender"]:
        for a in V["age"]:
            for m in V["muscle"]:
                for w in V["weight"]:
                    for h in V["height"]:
                        out.append((f"height:{g}-{a}-{m}-{w}-{h}", f"{md}height/{g}-{age_file(a)}-{m}-{w}-{h}.target.gz", a == "newborn"))
    for g in V["gender"]:
        for a in V["age"]:
            if a in ("newborn", "baby"):
                continue
            for m in V["muscle"]:
                for w in V["weight"]:
                    for p in V["proportions"]:
                        out.append((f"proportions:{g}-{a}-{m}-{w}-{p}", f"{md}proportions/{g}-{a}-{m}-{w}-{p}.target.gz", False))
    for a in V["age"]:
        for m in V["muscle"]:
            for w in V["weight"]:
                for c in V["cupsize"]:
                    for f in V["firmness"]:
                        path = f"{DATA}mpfb2/targets/breast/female-{a}-{m}-{w}-{c}-{f}.target.gz"
                        if path in names:
                            out.append((f"breast:female-{a}-{m}-{w}-{c}-{f}", path, False))
    return out


def _regressor(groups_unique, spec):
    if spec["strategy"] == "VERTEX":
        return [spec["vertex_index"]]
    if spec["strategy"] == "CUBE":
        return groups_unique[spec["cube_name"]]
    if spec["strategy"] == "MEAN":
        return spec["vertex_indices"]
    raise SystemExit(f"unknown joint strategy {spec['strategy']}")


def build(wheel, out_dir):
    with open(wheel, "rb") as f:
        wheel_bytes = f.read()
    if sha256_bytes(wheel_bytes) != WHEEL_SHA256:
        raise SystemExit(f"{wheel}: sha256 differs from the pinned anny {VERSION} wheel")
    zw = zipfile.ZipFile(io.BytesIO(wheel_bytes))
    names = set(zw.namelist())
    sources = {}

    def read(path):
        data = zw.read(path)
        sources[path] = sha256_bytes(data)
        return data

    # --- mesh
    verts_dm, uvs, groups = parse_obj(read(DATA + "mpfb2/3dobjs/base.obj").decode())
    n_base = len(verts_dm)
    faces, ftc = [], []
    for g in ("body", "helper-l-eye", "helper-r-eye", "helper-tongue"):
        faces += groups[g][0]
        ftc += groups[g][1]
    faces, ftc = np.array(faces, np.int64), np.array(ftc, np.int64)
    assert faces.shape[1] == 4, "expected an all-quad base mesh"
    drop = np.isin(faces, EDIT_DISCARD).any(1)
    vt_of = {}
    for fv, ft in zip(faces[drop].ravel(), ftc[drop].ravel()):
        assert vt_of.setdefault(int(fv), int(ft)) == int(ft)
    caps = np.array(EDIT_CAPS, np.int64)
    caps_t = np.vectorize(lambda v: vt_of[int(v)])(caps)
    faces = np.concatenate([faces[~drop], caps])
    ftc = np.concatenate([ftc[~drop], caps_t])
    kept = np.unique(faces)                       # base-mesh index of each model vertex
    old_to_new = np.full(n_base, -1, np.int64)
    old_to_new[kept] = np.arange(len(kept))
    quads = old_to_new[faces]
    template_dm = verts_dm[kept]
    # triangulate along the shorter diagonal (the package's rule), measured like the package does (in its
    # rotated metre frame) so that near-ties split the same way
    eps = 2.220446049250313e-16   # the package's cos(90 degrees)
    W = 0.1 * np.array([[1.0, 0, 0], [0, eps, -1.0], [0, 1.0, eps]])
    t_anny = (template_dm[:, None, :] * W[None]).sum(-1)
    a, b, c, d = (t_anny[quads[:, i]] for i in range(4))
    first = np.linalg.norm(a - c, axis=1) < np.linalg.norm(b - d, axis=1)
    tri = np.where(first[:, None, None], np.stack([quads[:, [0, 1, 2]], quads[:, [2, 3, 0]]], 1),
                   np.stack([quads[:, [0, 1, 3]], quads[:, [3, 1, 2]]], 1)).reshape(-1, 3)
    tri_uv = np.where(first[:, None, None], np.stack([ftc[:, [0, 1, 2]], ftc[:, [2, 3, 0]]], 1),
                      np.stack([ftc[:, [0, 1, 3]], ftc[:, [3, 1, 2]]], 1)).reshape(-1, 3)

    # --- rig (bone order as the package builds it: depth-first from the root, children in file order)
    rig = json.loads(read(DATA + "mpfb2/rigs/standard/rig.default.json"))
    rig = rig.get("bones", rig)
    wts = json.loads(read(DATA + "mpfb2/rigs/standard/weights.default.json"))["weights"]
    roots = [k for k, v in rig.items() if not v.get("parent")]
    assert len(roots) == 1
    labels, parents = [], []

    def visit(label, parent):
        idx = len(labels)
        labels.append(label)
        parents.append(parent)
        for child, v in rig.items():
            if child not in labels and v.get("parent") == label:
                visit(child, idx)

    visit(roots[0], -1)
    keep = [i for i, l in enumerate(labels) if l not in BONES_REMOVED]
    assert keep[0] == 0
    new_of = {o: n for n, o in enumerate(keep)}

    def target(i):
        while i not in new_of:
            i = parents[i]
        return new_of[i]

    bone_labels = [labels[i] for i in keep]
    bone_parents = np.array([-1] + [target(parents[i]) for i in keep[1:]], np.int64)
    dense = np.zeros((n_base, len(labels)))
    for j, l in enumerate(labels):
        for v, w in wts.get(l, []):
            dense[v, j] += w
    sums = dense.sum(1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        dense = dense / sums
    folded = np.zeros((n_base, len(keep)))
    np.add.at(folded.T, np.array([target(i) for i in range(len(labels))]), dense.T)
    weights = folded[kept]
    assert np.isfinite(weights).all() and np.allclose(weights.sum(1), 1.0)
    wv, wj = np.nonzero(weights > 0)

    groups_unique = {k: np.unique(np.array(v[0])) for k, v in groups.items()}
    tail_idx = [np.asarray(_regressor(groups_unique, rig[labels[i]]["tail"]), np.int64) for i in keep]
    rolls = np.array([rig[labels[i]]["roll"] for i in keep])
    # Tails may sit on helper vertices the model drops, so they get their own template and blend shapes.
    tail_vertices = np.unique(np.concatenate(tail_idx))
    tail_pos = {int(v): i for i, v in enumerate(tail_vertices)}
    tail_reg = np.zeros((len(keep), len(tail_vertices)))
    for j, t in enumerate(tail_idx):
        for v in t:
            tail_reg[j, tail_pos[int(v)]] += 1.0 / len(t)

    # --- blend shapes
    bs = blendshape_list(names)
    bs_ptr, bs_vert, bs_delta, bs_newborn, bs_labels = [0], [], [], [], []
    cache = {}
    for label, path, newborn in bs:
        if path not in cache:
            cache[path] = parse_target(read(path), n_base)
        idx, q = cache[path]
        on_model = old_to_new[idx] >= 0
        idx, q = old_to_new[idx[on_model]], q[on_model]
        order = np.argsort(idx, kind="stable")
        idx, q = idx[order], q[order]
        assert len(idx) == 0 or np.all(np.diff(idx) > 0)
        bs_labels.append(label)
        bs_newborn.append(newborn)
        bs_vert.append(np.diff(idx, prepend=0))    # first entry absolute, then gaps
        bs_delta.append(q)
        bs_ptr.append(bs_ptr[-1] + len(idx))
    bs_vert = np.concatenate(bs_vert)
    bs_delta = np.ascontiguousarray(np.concatenate(bs_delta).T)   # 3 x N int16
    scale = np.array(NEWBORN_SCALE)
    tail_bs = np.zeros((len(bs), len(tail_vertices), 3))
    for k, (label, path, newborn) in enumerate(bs):
        idx, q = cache[path]
        sel_t = np.isin(idx, tail_vertices)
        tail_bs[k, [tail_pos[int(v)] for v in idx[sel_t]]] = q[sel_t] / 1000.0
        if newborn:
            tail_bs[k] = scale * tail_bs[k] + (scale - 1) / 3.0 * verts_dm[tail_vertices]
    tail_template = 0.1 * tail_reg @ verts_dm[tail_vertices]
    tail_blendshapes = 0.1 * np.einsum("jt,ktc->kjc", tail_reg, tail_bs)
    mask = np.zeros((len(bs), sum(len(v) for v in VARIATIONS.values())), np.uint8)
    flat = [x for v in VARIATIONS.values() for x in v]
    for k, label in enumerate(bs_labels):
        for comp in label.split(":")[1].split("-"):
            mask[k, flat.index(comp)] = 1

    # --- cached orientation data (anny frame: Z up; ours = rotate -90° about X)
    pth = read_pth(read(DATA + "cached/anny.pth"), "anny.pth")
    src_bones = [str(x) for x in pth["bone_labels"]]
    sel = [src_bones.index(l) for l in bone_labels]
    src_bs = {str(l): i for i, l in enumerate(pth["blendshape_labels"])}
    rows = [src_bs[l] for l in bs_labels]
    C = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # anny (Z up, facing -Y) -> ours (Y up, facing +Z)
    heads = np.asarray(pth["template_bone_heads"], np.float64)[sel] @ C.T
    heads_bs = np.asarray(pth["bone_heads_blendshapes"], np.float64)[rows][:, sel] @ C.T
    M = np.einsum("ab,jbc->jac", C, np.asarray(pth["bone_template_orientation_matrices"], np.float64)[sel])
    M_bs = np.einsum("ab,kjbc->kjac", C, np.asarray(pth["bone_orientation_blendshapes"], np.float64)[rows][:, sel])
    U = np.einsum("ab,jbc->jac", C, np.asarray(pth["reference_bone_orientations"], np.float64)[sel])
    # The core's FK needs the root's rest and reference frames to coincide (identity in anny's frame).
    R0 = np.linalg.svd(M[0])
    assert np.abs(M_bs[:, 0]).max() == 0 and np.allclose(U[0], C), "root orientation is not constant"
    assert np.allclose(R0[0] @ R0[2], C, atol=1e-12), "root rest frame is not the identity"

    # --- COCO keypoint regressor (per base-mesh vertex)
    coco = read_pth(read(DATA + "keypoints/coco.pth"), "coco.pth")
    kp_labels = list(coco.keys())
    kp = np.stack([np.asarray(coco[k], np.float64)[kept] for k in kp_labels])
    kv_k, kv_v = np.nonzero(kp)

    arrays = OrderedDict(
        format=np.array(1, np.int32),
        base_vertex_count=np.array(n_base, np.int32),
        template_dm=template_dm,                        # MakeHuman frame, decimetres (exact text values)
        base_vertex_index=kept.astype(np.int32),
        quads=quads.astype(np.int32),
        quad_uv_index=ftc.astype(np.int32),
        faces=tri.astype(np.int32),
        face_uv_index=tri_uv.astype(np.int32),
        uvs=uvs.astype(np.float32),
        bone_labels=np.array(bone_labels),
        bone_parents=bone_parents.astype(np.int32),
        bone_rolls=rolls,
        tail_template=tail_template,
        tail_blendshapes=tail_blendshapes.astype(np.float32),
        weight_vertex=wv.astype(np.int32),
        weight_bone=wj.astype(np.int16),
        weight_value=weights[wv, wj],
        blendshape_labels=np.array(bs_labels),
        blendshape_ptr=np.array(bs_ptr, np.int64),
        blendshape_vertex_gap=bs_vert.astype(np.uint16),  # per shape: first model vertex, then index gaps
        # offsets in thousandths of a decimetre (MakeHuman frame), 3 x N int16 split into low and high bytes
        # (value = 256 * high + low), which deflates far better than interleaved int16
        blendshape_delta_low=(bs_delta.astype(np.int32) & 0xFF).astype(np.uint8),
        blendshape_delta_high=(bs_delta.astype(np.int32) >> 8).astype(np.int8),
        blendshape_newborn=np.array(bs_newborn),
        blendshape_mask=mask,
        variation_labels=np.array(flat),
        newborn_scale=np.array(NEWBORN_SCALE),
        head_template=heads,
        head_blendshapes=heads_bs,
        orientation_template=M,
        orientation_blendshapes=M_bs,
        reference_orientations=U,
    )
    assert n_base < 65536
    kp_arrays = OrderedDict(
        labels=np.array(kp_labels),
        keypoint=kv_k.astype(np.int16),
        vertex=kv_v.astype(np.int32),
        weight=kp[kv_k, kv_v],
    )
    os.makedirs(out_dir, exist_ok=True)
    written = [
        ("anny.npz", arrays, [DATA + "mpfb2/3dobjs/base.obj", DATA + "cached/anny.pth",
                              DATA + "mpfb2/rigs/standard/rig.default.json",
                              DATA + "mpfb2/rigs/standard/weights.default.json", DATA + "mpfb2/targets/"]),
        ("anny_coco.npz", kp_arrays, [DATA + "keypoints/coco.pth"]),
    ]
    records = []
    for fname, arrs, srcs in written:
        path = os.path.join(out_dir, fname)
        write_npz(path, arrs)
        with open(path, "rb") as f:
            digest = sha256_bytes(f.read())
        main = srcs[0] if fname != "anny.npz" else DATA + "cached/anny.pth"
        src_digest = {s: sources[s] for s in srcs if s in sources}
        targets = sorted(p for p in sources if p.startswith(DATA + "mpfb2/targets/"))
        if DATA + "mpfb2/targets/" in srcs:
            h = hashlib.sha256()
            for p in targets:
                h.update(f"{p} {sources[p]}\n".encode())
            src_digest[DATA + "mpfb2/targets/"] = h.hexdigest()
        records.append(OrderedDict(
            file=fname, sha256=digest, source_package="anny", version=VERSION,
            source_file=main, source_sha256=sources[main], source_files=src_digest,
            wheel_sha256=WHEEL_SHA256, licence=LICENCE,
            licence_by_source=OrderedDict((src, _source_licence(src)) for src in src_digest)))
    prov = OrderedDict(
        family="anny",
        built_by="tools/build_anny.py (.venv, no torch)",
        licence_texts=["licenses/CC0-1.0.md", "licenses/Apache-2.0.txt", "licenses/anny-LICENSE-header.txt",
                       "licenses/NOTICE"],
        note=("Built by tools/build_anny.py from the anny 0.6.2 wheel without importing torch. Frame: metres, "
              "Y up, body facing +Z. The targets' digest hashes the sorted '<path> <sha256>' lines of every "
              "target read."),
        files=records)
    with open(os.path.join(out_dir, "PROVENANCE.json"), "w", encoding="utf-8") as f:
        json.dump(prov, f, indent=1)
        f.write("\n")
    return records


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel", help="path to anny-0.6.2-py3-none-any.whl (default: cache, else pip download)")
    ap.add_argument("--out", default=os.path.join(ROOT, "assets", "anny"))
    ap.add_argument("--check", action="store_true", help="rebuild into a temp folder and compare with --out")
    args = ap.parse_args()
    wheel = find_wheel(args.wheel)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            build(wheel, tmp)
            bad = [n for n in sorted(os.listdir(tmp))
                   if open(os.path.join(tmp, n), "rb").read() != open(os.path.join(args.out, n), "rb").read()]
        print("reproducible" if not bad else f"differs: {bad}")
        sys.exit(1 if bad else 0)
    for r in build(wheel, args.out):
        size = os.path.getsize(os.path.join(args.out, r["file"]))
        print(f"{r['file']}: {size / 1e6:.2f} MB sha256 {r['sha256']}")


if __name__ == "__main__":
    main()

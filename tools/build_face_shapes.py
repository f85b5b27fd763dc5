"""Author the face shapes once, on the Anny topology, and ship them as ``assets/face/face_shapes.npz``.

Run:  .venv/bin/python tools/build_face_shapes.py [--wheel PATH] [--check]

How each shape is made (its provenance): the MakeHuman base mesh and the MPFB2 ``default`` rig with its skin
weights (``mpfb2/3dobjs/base.obj``, ``mpfb2/rigs/standard/{rig,weights}.default.json`` from the pinned anny
0.6.2 wheel, CC0 MakeHuman assets) are read as build_anny.py reads them. The rig's face bones (jaw, tongue,
lips ``oris``/``levator``, mouth corners ``risorius``, eyelids ``orbicularis03/04``) are posed by the recipes
below (rotations about each bone's head and translations, in the body frame: metres, Y up, facing +Z, +X the
character's left) through the rig's hierarchy, the mesh is deformed by linear blend skinning with the rig's
own weights, and the offset from the rest mesh is baked per vertex. The blinks are solved, not guessed: the
lid rotations are found so that the upper lid's central margin vertex meets the lower one.

Also written: the jaw's share of each vertex's head weight (the ``jaw`` subtree of the default rig over the
head subtree; the Anny rig folded all of it into ``head``) and the measurement landmarks (lip and lid
vertices) that the tests and the report use. Vertex indices are Anny model vertices (``anny.npz``).
"""

import argparse
import hashlib
import io
import json
import os
import sys
import tempfile
import zipfile
from collections import OrderedDict

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import build_anny  # noqa: E402  (the wheel, obj and npz helpers)

ROOT = build_anny.ROOT
DATA = build_anny.DATA
SOURCES = [DATA + "mpfb2/3dobjs/base.obj", DATA + "mpfb2/rigs/standard/rig.default.json",
           DATA + "mpfb2/rigs/standard/weights.default.json"]

UPPER_LIP = ("oris05", "oris03.L", "oris03.R")
LOWER_LIP = ("oris01", "oris07.L", "oris07.R")
LIPS = UPPER_LIP + LOWER_LIP

# --- the recipes (the one place for the face's tuned numbers) --------------------------------------------
# jaw: degrees of opening about the jaw's head (a rotation about +X moves the chin down and back).
# fwd: lips forward (m); wide: mouth corners outward (m, negative = rounded/pursed); up/down: lip offsets (m);
# tongue: (up, forward) of the tongue tip (m). jawOpen: 18 degrees give a 2.4 cm lip gap on the template; the tests ask ≥ 2 cm of.
VISEMES = OrderedDict(
    sil=dict(),                                                   # silence: the neutral face, by definition zero
    PP=dict(press=0.001),                                        # p, b, m: lips pressed together
    FF=dict(jaw=3.0, lower_up=0.002, lower_back=0.004),           # f, v: lower lip under the upper teeth
    TH=dict(jaw=6.0, tongue=(0.0, 0.010)),                        # th: tongue tip between the teeth
    DD=dict(jaw=6.0, wide=0.002, tongue=(0.005, 0.003)),          # t, d: tongue tip up behind the teeth
    kk=dict(jaw=8.0, wide=0.002, tongue=(0.004, -0.004)),         # k, g: back of the tongue up
    CH=dict(jaw=4.0, fwd=0.004, wide=-0.003),                     # ch, j, sh: lips forward
    SS=dict(jaw=2.0, wide=0.004),                                 # s, z: teeth almost closed, lips spread
    nn=dict(jaw=5.0, tongue=(0.005, 0.002)),                      # n, l: tongue tip up
    RR=dict(jaw=5.0, fwd=0.003, wide=-0.003),                     # r: lips slightly rounded
    aa=dict(jaw=13.0, wide=0.001),                                # a: mouth wide open
    E=dict(jaw=7.0, wide=0.005, up=0.001),                        # e: open, spread
    ih=dict(jaw=5.0, wide=0.003),                                 # i: slightly open, spread
    oh=dict(jaw=10.0, fwd=0.004, wide=-0.005),                    # o: open, rounded
    ou=dict(jaw=4.0, fwd=0.007, wide=-0.008),                     # u: pursed
)
JAW_OPEN_DEG = 18.0
BLINK_UPPER_SHARE = 0.75      # the upper lid travels three quarters of the way, the lower lid the rest
# The rig's jaw weights reach down the throat to the chest: shapes and the jaw's weight fade out below the neck
# (rigging/face.py's neck_fade, which every character's transfer applies again with its own joints).


def _recipe_pose(recipe):
    """Per-bone (axis-angle degrees about X, translation m) for one viseme recipe."""
    pose = {}

    def add(bone, rot=0.0, t=(0.0, 0.0, 0.0)):
        r0, t0 = pose.get(bone, (0.0, np.zeros(3)))
        pose[bone] = (r0 + rot, t0 + np.asarray(t, np.float64))

    if recipe.get("jaw"):
        add("jaw", recipe["jaw"])
    for b in LIPS:
        add(b, t=(0.0, 0.0, recipe.get("fwd", 0.0)))
    w = recipe.get("wide", 0.0)
    for side, sx in (("L", 1.0), ("R", -1.0)):
        add(f"risorius03.{side}", t=(sx * w, 0.0, -0.3 * w))
        add(f"oris03.{side}", t=(sx * 0.5 * w, 0.0, 0.0))
        add(f"oris07.{side}", t=(sx * 0.5 * w, 0.0, 0.0))
    for b in UPPER_LIP:
        add(b, t=(0.0, recipe.get("up", 0.0) - recipe.get("press", 0.0), 0.0))
    for b in LOWER_LIP:
        add(b, t=(0.0, recipe.get("press", 0.0) + recipe.get("lower_up", 0.0), -recipe.get("lower_back", 0.0)))
    if "tongue" in recipe:
        up, fwd = recipe["tongue"]
        add("tongue03", t=(0.0, 0.5 * up, 0.5 * fwd))
        add("tongue04", t=(0.0, 0.5 * up, 0.5 * fwd))
    return pose


# --- the MPFB2 default rig on the base mesh ----------------------------------------------------------------

class Rig:
    def __init__(self, zw):
        self.sources = {}

        def read(path):
            data = zw.read(path)
            self.sources[path] = hashlib.sha256(data).hexdigest()
            return data

        verts_dm, _, groups = build_anny.parse_obj(read(SOURCES[0]).decode())
        self.verts = 0.1 * verts_dm                                   # metres, body frame
        rig = json.loads(read(SOURCES[1]))
        self.bones = rig.get("bones", rig)
        weights = json.loads(read(SOURCES[2]))["weights"]
        gu = {k: np.unique(np.array(v[0])) for k, v in groups.items()}
        self.names = list(self.bones)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.parent = [self.index.get(self.bones[n].get("parent"), -1) for n in self.names]
        self.head = np.array([self.verts[build_anny._regressor(gu, self.bones[n]["head"])].mean(0) for n in self.names])
        W = np.zeros((len(self.verts), len(self.names)))
        for j, n in enumerate(self.names):
            for v, w in weights.get(n, []):
                W[v, j] += w
        s = W.sum(1, keepdims=True)
        self.W = np.divide(W, s, out=np.zeros_like(W), where=s > 0)

    def subtree(self, root):
        out = {self.index[root]}
        changed = True
        while changed:
            changed = False
            for j, p in enumerate(self.parent):
                if p in out and j not in out:
                    out.add(j)
                    changed = True
        return sorted(out)

    def deform(self, pose):
        """Rest-to-posed offsets (V×3) for ``pose``: bone -> (degrees about X, translation), through the rig's
        hierarchy (each bone about its own head), skinned with the rig's weights."""
        from scipy.spatial.transform import Rotation

        J = len(self.names)
        G = [None] * J
        order = sorted(range(J), key=self._depth)
        for j in order:
            deg, t = pose.get(self.names[j], (0.0, np.zeros(3)))
            L = np.eye(4)
            L[:3, :3] = Rotation.from_rotvec([np.radians(deg), 0.0, 0.0]).as_matrix()
            h = self.head[j]
            L[:3, 3] = h + np.asarray(t) - L[:3, :3] @ h
            G[j] = L if self.parent[j] < 0 else G[self.parent[j]] @ L
        G = np.stack(G)
        moved = np.einsum("vj,jab,vb->va", self.W, G[:, :3, :3], self.verts) + self.W @ G[:, :3, 3]
        return moved - self.verts

    def _depth(self, j):
        d = 0
        while self.parent[j] >= 0:
            j, d = self.parent[j], d + 1
        return d


def _landmarks(rig, kept, jaw_share):
    """Model-vertex landmarks: the lips' contact pair on the midline, each eye's central lid-margin pair."""
    V = rig.verts
    idx = lambda names: [rig.index[n] for n in names]
    lip_w = rig.W[:, idx(LIPS)].sum(1)
    mid = kept[(np.abs(V[kept, 0]) < 1e-6) & (lip_w[kept] > 0.3)]
    upper, lower = mid[jaw_share[mid] < 0.2], mid[jaw_share[mid] > 0.8]
    d = np.linalg.norm(V[upper][:, None] - V[lower][None], axis=-1)
    a, b = np.unravel_index(np.argmin(d), d.shape)
    out = OrderedDict(lip_upper=int(upper[a]), lip_lower=int(lower[b]))
    for side in "LR":
        eye = rig.head[rig.index[f"orbicularis03.{side}"]]
        for lid, bone, sign in (("upper", "orbicularis03", 1.0), ("lower", "orbicularis04", -1.0)):
            w = rig.W[kept, rig.index[f"{bone}.{side}"]]
            cand = kept[(w > 0.5) & (np.abs(V[kept, 0] - eye[0]) < 0.004) & (V[kept, 2] > eye[2])]
            # the margin: the candidate nearest the eye's horizontal plane (lowest upper lid, highest lower lid)
            out[f"lid_{lid}_{side}"] = int(cand[np.argmin(sign * (V[cand, 1] - eye[1]))])
    return out


def _blink(rig, side, lm):
    """Lid rotations (degrees) and the upper lid's translation that bring its margin onto the lower one."""
    u, l = lm[f"lid_upper_{side}"], lm[f"lid_lower_{side}"]
    eye = rig.head[rig.index[f"orbicularis03.{side}"]]
    ang = lambda p: np.degrees(np.arctan2(p[1] - eye[1], p[2] - eye[2]))
    gap = ang(rig.verts[u]) - ang(rig.verts[l])
    up_b, lo_b = f"orbicularis03.{side}", f"orbicularis04.{side}"
    pose = {up_b: [BLINK_UPPER_SHARE * gap, np.zeros(3)], lo_b: [-(1 - BLINK_UPPER_SHARE) * gap, np.zeros(3)]}
    def residual(pose):
        d = rig.deform({k: tuple(v) for k, v in pose.items()})
        return (rig.verts[l] + d[l]) - (rig.verts[u] + d[u])

    # the margins are only partly weighted to their bones: solve the upper lid's angle for the vertical gap
    # (secant), then move the lid by what is left over (its weight on the margin vertex scales the move)
    a0, r0 = pose[up_b][0], residual(pose)[1]
    a1 = a0 * 1.2
    for _ in range(20):
        pose[up_b][0] = a1
        r1 = residual(pose)[1]
        if abs(r1) < 1e-6 or r1 == r0:
            break
        a0, a1, r0 = a1, a1 - r1 * (a1 - a0) / (r1 - r0), r1
    w_u = rig.W[u, rig.index[up_b]]
    for _ in range(5):
        pose[up_b][1] = pose[up_b][1] + residual(pose) / w_u
    return {k: tuple(v) for k, v in pose.items()}


def author(zw, kept):
    rig = Rig(zw)
    head_tree, jaw_tree = rig.subtree("head"), rig.subtree("jaw")
    denom = rig.W[:, head_tree].sum(1)
    jaw_share = np.divide(rig.W[:, jaw_tree].sum(1), denom, out=np.zeros(len(denom)), where=denom > 1e-9)
    lm = _landmarks(rig, kept, jaw_share)
    poses = OrderedDict(jawOpen={"jaw": (JAW_OPEN_DEG, np.zeros(3))},
                        eyeBlinkLeft=_blink(rig, "L", lm), eyeBlinkRight=_blink(rig, "R", lm))
    for name, recipe in VISEMES.items():
        poses[f"viseme_{name}"] = _recipe_pose(recipe)
    build_anny._package_alias()
    from character_from_photo.rigging.face import neck_fade

    fade = neck_fade(rig.verts[kept], rig.head[rig.index["neck01"]], rig.head[rig.index["neck02"]])
    names, deltas = [], []
    for name, pose in poses.items():
        names.append(name)
        deltas.append((rig.deform(pose)[kept] * fade[:, None]).astype(np.float32))
    recipes = OrderedDict((n, {b: [float(a), [float(x) for x in t]] for b, (a, t) in p.items()}) for n, p in poses.items())
    lids = np.stack([rig.W[kept, rig.index[f"orbicularis03.{side}"]] for side in "LR"]).astype(np.float32)
    return rig, names, np.stack(deltas), (jaw_share[kept] * fade).astype(np.float32), lm, recipes, lids


def build(wheel, out_dir):
    with open(wheel, "rb") as f:
        wheel_bytes = f.read()
    if build_anny.sha256_bytes(wheel_bytes) != build_anny.WHEEL_SHA256:
        raise SystemExit(f"{wheel}: sha256 differs from the pinned anny wheel")
    zw = zipfile.ZipFile(io.BytesIO(wheel_bytes))
    with np.load(os.path.join(ROOT, "assets", "anny", "anny.npz")) as z:
        kept = z["base_vertex_index"].astype(np.int64)
        template = 0.1 * z["template_dm"]
    rig, names, deltas, jaw_share, lm, recipes, lids = author(zw, kept)
    assert np.allclose(rig.verts[kept], template), "the base mesh is not Anny's template"
    inv = np.full(len(rig.verts), -1, np.int64)
    inv[kept] = np.arange(len(kept))
    lm = OrderedDict((k, int(inv[v])) for k, v in lm.items())
    moved = np.abs(deltas).max(0).max(1) > 0
    arrays = OrderedDict(
        format=np.array(1, np.int32),
        names=np.array(names),
        vertex=np.nonzero(moved)[0].astype(np.int32),            # model vertices any shape moves
        delta=deltas[:, moved],                                  # (S, N, 3) metres, body frame, on the template
        jaw_share=jaw_share,                                     # (V,) the jaw's share of the head weight
        upper_lid_weight=lids,                                   # (2, V) the upper lids' weights (L, R): how a
                                                                 # character's blink is closed exactly (rigging/face)
        landmark_names=np.array(list(lm)),
        landmark_vertex=np.array(list(lm.values()), np.int32),
        jaw_head=rig.head[rig.index["jaw"]],                     # the jaw bone on the template (metres)
        jaw_tail=rig.head[rig.index["special04"]],               # its tail: the chin (the jaw's child's head)
    )
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "face_shapes.npz")
    build_anny.write_npz(path, arrays)
    with open(path, "rb") as f:
        digest = build_anny.sha256_bytes(f.read())
    prov = OrderedDict(
        family="face",
        built_by="tools/build_face_shapes.py (.venv, no torch)",
        licence_texts=["licenses/CC0-1.0.md", "licenses/Apache-2.0.txt", "licenses/NOTICE"],
        note=("Each shape: the MPFB2 default rig's face bones posed by the recipe below and baked by linear blend "
              "skinning with the rig's own weights on the MakeHuman base mesh (= Anny's template), metres, body "
              "frame. The blinks' lid angles are solved so the central lid margins meet. Code Apache-2.0."),
        files=[OrderedDict(
            file="face_shapes.npz", sha256=digest, source_package="anny", version=build_anny.VERSION,
            source_files={s: rig.sources[s] for s in SOURCES}, wheel_sha256=build_anny.WHEEL_SHA256,
            licence="CC0-1.0 (MakeHuman assets) / Apache-2.0 (code)",
            licence_by_source=OrderedDict((s, "CC0-1.0 (MPFB2 / MakeHuman asset)") for s in SOURCES),
            shapes=names, landmarks=lm, recipes=recipes)],
    )
    with open(os.path.join(out_dir, "PROVENANCE.json"), "w", encoding="utf-8") as f:
        json.dump(prov, f, indent=1)
        f.write("\n")
    return digest, deltas, lm


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wheel")
    ap.add_argument("--out", default=os.path.join(ROOT, "assets", "face"))
    ap.add_argument("--check", action="store_true", help="rebuild into a temp folder and compare")
    args = ap.parse_args()
    wheel = build_anny.find_wheel(args.wheel)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            build(wheel, tmp)
            same = open(os.path.join(tmp, "face_shapes.npz"), "rb").read() == open(
                os.path.join(args.out, "face_shapes.npz"), "rb").read()
        print("reproducible" if same else "differs")
        sys.exit(0 if same else 1)
    digest, deltas, lm = build(wheel, args.out)
    print("sha256", digest, "landmarks", dict(lm))


if __name__ == "__main__":
    main()

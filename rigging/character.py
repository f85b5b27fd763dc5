"""The one hand-off type between the bpy-free core and Blender: a rigged character in its rest pose.

Units are metres in the body model's own frame (Y up, the body facing +Z); ``scene/build.py`` converts to
Blender's Z-up exactly once. Rotations follow ``rigging/body/skinning.py``: ``photo_pose[j]`` is joint j's local
rotation relative to the rest pose, expressed in the rest pose's (axis-aligned) body frame, applied about
the joint; ``photo_translation`` moves the root joint. Posing the rest mesh with these through linear
blend skinning (``skin_indices``/``skin_weights``) gives the character as it stood in the photo.
"""

from dataclasses import dataclass, field

import numpy as np

from ..errors import ModelError


@dataclass
class Character:
    name: str
    rest_verts: np.ndarray            # (V, 3) float64, metres, body frame (Y up, facing +Z)
    faces: np.ndarray                 # (F, 3) int32
    joint_names: list                 # J names, from the body model
    parents: np.ndarray               # (J,) int, parents first, root -1
    rest_joints: np.ndarray           # (J, 3) joint (bone head) positions in the rest pose
    skin_indices: np.ndarray          # (V, 4) int32 joint indices
    skin_weights: np.ndarray          # (V, 4) float32, rows sum to 1 (unused slots weigh 0)
    joint_tails: np.ndarray = None    # (J, 3) optional bone tails (towards children)
    loop_uvs: np.ndarray = None       # (F, 3, 2) float32 per face corner, or None
    texture: np.ndarray = None        # (H, W, 4) uint8 sRGB, or None
    vertex_colors: np.ndarray = None  # (V, 3) float32 sRGB in [0, 1], or None
    photo_pose: np.ndarray = None     # (J, 3, 3) local rotations relative to the rest pose
    photo_translation: np.ndarray = None  # (3,) root translation in the photo pose
    camera: dict = None               # the photo's camera, or None
    metadata: dict = field(default_factory=dict)  # provenance, body model, paths, versions
    shape_keys: dict = None           # {name: (V, 3) float32 offsets from rest_verts, metres}, or None

    @property
    def n_verts(self):
        return len(self.rest_verts)

    @property
    def n_joints(self):
        return len(self.joint_names)

    def validate(self):
        """Check shapes, index ranges and weight sums; raise ModelError naming the first problem."""

        def fail(msg):
            raise ModelError(f"Character '{self.name}': {msg}")

        def shape_of(arr, name):
            if arr is None:
                fail(f"{name} is missing")
            return np.shape(arr)

        V = shape_of(self.rest_verts, "rest_verts")
        if len(V) != 2 or V[1] != 3 or V[0] == 0:
            fail(f"rest_verts must be (V, 3) with V > 0, got {V}")
        nv = V[0]
        if not np.all(np.isfinite(self.rest_verts)):
            fail("rest_verts hold NaN or infinite values")
        F = shape_of(self.faces, "faces")
        if len(F) != 2 or F[1] != 3:
            fail(f"faces must be (F, 3), got {F}")
        if F[0] and (np.min(self.faces) < 0 or np.max(self.faces) >= nv):
            fail("faces index vertices that do not exist")
        J = len(self.joint_names)
        if J == 0:
            fail("there are no joints")
        if len(set(self.joint_names)) != J:
            fail("joint names are not unique")
        parents = np.asarray(self.parents)
        if parents.shape != (J,):
            fail(f"parents must be ({J},), got {parents.shape}")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
            fail("joints must be ordered parents first with a single root (parents[0] == -1)")
        for name, arr in (("rest_joints", self.rest_joints), ("joint_tails", self.joint_tails)):
            if arr is None and name == "joint_tails":
                continue
            if shape_of(arr, name) != (J, 3):
                fail(f"{name} must be ({J}, 3), got {np.shape(arr)}")
        for name, arr in (("skin_indices", self.skin_indices), ("skin_weights", self.skin_weights)):
            if shape_of(arr, name) != (nv, 4):
                fail(f"{name} must be ({nv}, 4), got {np.shape(arr)}")
        if np.min(self.skin_indices) < 0 or np.max(self.skin_indices) >= J:
            fail("skin_indices name joints that do not exist")
        w = np.asarray(self.skin_weights, dtype=np.float64)
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            fail("skin_weights must be finite and non-negative")
        worst = np.max(np.abs(w.sum(axis=1) - 1.0))
        if worst > 1e-4:
            fail(f"skin weights of every vertex must sum to 1 (worst row is off by {worst:.2g})")
        if self.loop_uvs is not None and np.shape(self.loop_uvs) != (F[0], 3, 2):
            fail(f"loop_uvs must be ({F[0]}, 3, 2), got {np.shape(self.loop_uvs)}")
        if self.texture is not None:
            t = np.asarray(self.texture)
            if t.ndim != 3 or t.shape[2] != 4 or t.dtype != np.uint8:
                fail(f"texture must be (H, W, 4) uint8, got {t.shape} {t.dtype}")
        if self.vertex_colors is not None and np.shape(self.vertex_colors) != (nv, 3):
            fail(f"vertex_colors must be ({nv}, 3), got {np.shape(self.vertex_colors)}")
        if self.photo_pose is not None:
            R = np.asarray(self.photo_pose, dtype=np.float64)
            if R.shape != (J, 3, 3):
                fail(f"photo_pose must be ({J}, 3, 3), got {R.shape}")
            err = np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)))
            if err > 1e-4 or np.any(np.linalg.det(R) < 0):
                fail("photo_pose must hold rotation matrices")
        if self.photo_translation is not None and np.shape(self.photo_translation) != (3,):
            fail(f"photo_translation must be (3,), got {np.shape(self.photo_translation)}")
        for key, d in (self.shape_keys or {}).items():
            if not isinstance(key, str) or not key or np.shape(d) != (nv, 3) or not np.all(np.isfinite(d)):
                fail(f"shape key {key!r} must be a named ({nv}, 3) array of finite offsets")
        if not isinstance(self.metadata, dict):
            fail("metadata must be a dict")
        return self


def default_tails(rest_joints, parents, up=(0.0, 1.0, 0.0), min_length=0.01):
    """Bone tails (J×3): towards the child that best continues the incoming direction (parent→joint; the
    body's up for the root), so spines run up the spine and not into a collar or a hip; leaves continue
    their parent's direction at half its length (at least ``min_length``)."""
    joints = np.asarray(rest_joints, dtype=np.float64)
    parents = np.asarray(parents)
    J = len(joints)
    tails = np.empty_like(joints)
    children = [[] for _ in range(J)]
    for j in range(1, J):
        children[parents[j]].append(j)
    for j in range(J):
        incoming = joints[j] - joints[parents[j]] if parents[j] >= 0 else np.asarray(up, dtype=np.float64)
        n_in = np.linalg.norm(incoming)
        direction = incoming / n_in if n_in > 1e-9 else np.asarray(up, dtype=np.float64)
        best, best_cos = None, -np.inf
        for c in children[j]:
            d = joints[c] - joints[j]
            n = np.linalg.norm(d)
            if n < min_length * 0.5:
                continue
            cos = float(np.dot(d / n, direction))
            if cos > best_cos:
                best, best_cos = c, cos
        if best is not None:
            tails[j] = joints[best]
        else:
            length = max(0.5 * n_in, min_length) if parents[j] >= 0 else 0.1
            tails[j] = joints[j] + direction * length
    return tails

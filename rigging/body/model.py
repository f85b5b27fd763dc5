"""The body-model interface shared by SMPL (learned path) and Anny (built-in path).

A body model is a template mesh with a joint tree, shape blend shapes and skinning weights. The core
only needs what is below; each implementation fills ``shaped`` (and SMPL ``pose_offsets``).
"""

from dataclasses import dataclass

import numpy as np

from . import skinning


@dataclass
class Posed:
    verts: np.ndarray       # …×V×3 posed vertices
    joints: np.ndarray      # …×J×3 posed joint positions
    transforms: np.ndarray  # …×J×4×4 skinning transforms (rest point → posed point)
    world: np.ndarray       # …×J×4×4 joint world transforms


class BodyModel:
    """Base class. Subclasses set the attributes and implement ``shaped``."""

    name = "body"
    joint_names: tuple = ()
    parents: np.ndarray = None   # (J,) int, parents first, root -1
    faces: np.ndarray = None     # (F, 3) int
    weights: np.ndarray = None   # (V, J) float, rows sum to 1
    n_shape = 0

    @property
    def n_joints(self):
        return len(self.parents)

    def zero_shape(self):
        return np.zeros(self.n_shape)

    def shaped(self, shape):
        """Rest-pose vertices (V×3) and joints (J×3) for shape parameters ``shape``."""
        raise NotImplementedError

    def pose_offsets(self, rotmats):
        """Pose-dependent corrective offsets added before skinning (…×V×3); none by default."""
        return 0.0

    def forward(self, shape, rotmats, translation=None):
        """Posed body for ``shape`` and local joint rotations ``rotmats`` (…×J×3×3)."""
        verts, joints = self.shaped(shape)
        G, posed_joints = skinning.forward_kinematics(rotmats, joints, self.parents, translation)
        A = skinning.skinning_transforms(G, joints)
        rest = verts + self.pose_offsets(rotmats)
        return Posed(skinning.lbs(rest, self.weights, A), posed_joints, A, G)

"""Body parts for texturing: which part (garment region) each surface vertex belongs to, which parts may touch
without one hiding the other, and an axis per part along which the back fill takes its statistics.

Parts (``body_parts.PARTS``) follow the dominant bone of each vertex (Anny/MPFB2 bone names): ``head`` (head, eyes
and neck: the back of the head and the neck are filled from the hair or skin at their sides), ``torso`` (spine, clavicles, shoulders,
pelvis: the shirt and the waistband), upper and lower arms, hands, upper and lower legs, feet, left and right.
``ADJACENT`` lists the parts that meet on the body (a joint between them): a surface point of one next to a pixel of
an adjacent part is normal; next to a non-adjacent part in front of it (a hand on the chest, crossed arms, one thigh
over the other) it lies along an occlusion edge whose photo colour may belong to the occluder.
"""

import numpy as np

from ...rigging.body.parts import HEAD, PART_INDEX, PARTS, TORSO, bone_parts as _bone_parts_by_name

from .tuning import HEAD_AXIS_M

ADJACENT = {("head", "torso")} | {pair for s in (".L", ".R") for pair in
                                  (("torso", "upperarm" + s), ("upperarm" + s, "lowerarm" + s),
                                   ("lowerarm" + s, "hand" + s), ("torso", "upperleg" + s),
                                   ("upperleg" + s, "lowerleg" + s), ("lowerleg" + s, "foot" + s))}


def vertex_parts(weights, joint_names):
    """(V,) part of each vertex from its dense (V, J) skinning weights: the part of its dominant bone."""
    return _bone_parts_by_name(joint_names)[np.asarray(weights).argmax(axis=1)]


def compatible():
    """(P, P) bool: the parts may share an outline without one occluding the other (same or adjacent)."""
    n = len(PARTS)
    ok = np.eye(n, dtype=bool)
    for a, b in ADJACENT:
        ok[PART_INDEX[a], PART_INDEX[b]] = ok[PART_INDEX[b], PART_INDEX[a]] = True
    return ok


def mirror_part():
    """(P,) index of each part's left/right counterpart (itself for head and torso)."""
    return np.array([PART_INDEX[p.replace(".L", ".X").replace(".R", ".L").replace(".X", ".R")] for p in PARTS])


# axis of each part for the back fill: (from joint, to joint); the head's runs from the neck up through the head
_AXES = {"head": ("neck01", "head"), "torso": ("root", "neck01")}
for _s in (".L", ".R"):
    _AXES.update({"upperarm" + _s: ("upperarm01" + _s, "lowerarm01" + _s),
                  "lowerarm" + _s: ("lowerarm01" + _s, "wrist" + _s),
                  "hand" + _s: ("wrist" + _s, "finger3-1" + _s),
                  "upperleg" + _s: ("upperleg01" + _s, "lowerleg01" + _s),
                  "lowerleg" + _s: ("lowerleg01" + _s, "foot" + _s),
                  "foot" + _s: ("foot" + _s, "toe3-1" + _s)})


def part_axes(joint_names, joints, head_up=None):
    """(P, 2, 3) start and end point of each part's axis from the posed joints (J, 3) of the named skeleton; a part
    whose joints the skeleton lacks gets the torso's axis. ``head_up``: the head's own up direction in the pose
    (the head bone's world rotation applied to the rest pose's up); the head's axis then runs from the neck along
    it (the neck-to-head bone leans forward, towards the face)."""
    names = list(joint_names)
    joints = np.asarray(joints, dtype=np.float64)
    out = np.zeros((len(PARTS), 2, 3))
    for i, p in enumerate(PARTS):
        a, b = _AXES[p]
        if a in names and b in names:
            out[i] = joints[names.index(a)], joints[names.index(b)]
        else:
            out[i] = out[TORSO] if i > TORSO else (joints.min(0), joints.max(0))
    if head_up is not None and "neck01" in names:
        u = np.asarray(head_up, dtype=np.float64)
        out[HEAD] = joints[names.index("neck01")], joints[names.index("neck01")] + HEAD_AXIS_M * u / np.linalg.norm(u)
    return out


def part_coordinates(points, parts, axes, eye=(0.0, 0.0, 0.0)):
    """Cylindrical coordinates of each point about its part's axis: the distance (metres) of its projection along
    the axis from the axis start, its azimuth (degrees, 0–180) from the direction towards the camera at ``eye``
    (0: the middle of the part's front as the camera sees it, 90: its sides, 180: the middle of its back), and its
    distance from the axis (metres)."""
    p = np.asarray(points, dtype=np.float64)
    a, b = axes[parts, 0], axes[parts, 1]
    d = b - a
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    s = np.einsum("nc,nc->n", p - a, d)
    foot = a + s[:, None] * d
    out = p - foot
    cam = np.asarray(eye, dtype=np.float64)[None] - foot
    out -= np.einsum("nc,nc->n", out, d)[:, None] * d
    cam -= np.einsum("nc,nc->n", cam, d)[:, None] * d
    cosang = np.einsum("nc,nc->n", out, cam) / np.maximum(np.linalg.norm(out, axis=1) * np.linalg.norm(cam, axis=1),
                                                          1e-12)
    return s, np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))), np.linalg.norm(out, axis=1)

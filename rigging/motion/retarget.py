"""Retarget a BVH clip onto a character's skeleton (no bpy).

Both skeletons are described in one convention: world rest positions in a Y-up frame with the body
facing +Z (the body model's frame, and what most BVH files use), local rotations relative to the rest pose.

1. The clip's up axis is detected from its rest hips-to-head vector (``bone_roles.detect_up``); a Z-up
   (or otherwise turned) file is turned Y-up before anything else. Its units (metres, centimetres,
   inches, …) are detected from the leg length and reported.
2. Each skeleton's joints get *roles* (hips, spine, chest, neck, head, thigh.L, forearm.R, index2.L, …)
   from its structure (``bone_roles.assign_roles``): the same rule for every naming.
3. For each role both have, a fixed *rest correction* C turns the target's rest bone direction onto the
   source's (T-pose vs A-pose vs arms at the sides): the smallest rotation between the two directions
   (each bone points to the next role both skeletons have, else along its tail); hips and chest also
   align their left-right axis.
4. Per frame, a mapped target bone's world rotation (relative to its rest) is the source bone's world
   rotation times C: the full rotation, twist about the bone included. Target bones the source has only
   a generic stand-in for (one CMU finger bone for four fingers, one toe bone for five toes) copy the
   world rotation of the bone that stands for them; every other target bone keeps its rest pose relative to
   its parent. Local rotations follow from the world ones.
5. Root motion is the source hips' trajectory scaled by the leg-length ratio, starting from where the
   character stands; the floor (lowest foot/toe joint over the clip) is matched to the character's.
6. Clips are resampled to the scene's frame rate (slerp for rotations, linear for positions).
"""

from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError
from . import bone_roles
from . import bvh as bvh_mod
from .bone_roles import assign_roles  # noqa: F401  (re-exported)
from . import skeleton as skeleton_mod
from .skeleton import NEXT, ROLES, SIDES, Skeleton  # noqa: F401  (re-exported)
from ...geometry.rotations import align_two, angle_between, mat_to_quat, quat_to_mat, slerp, swing
from ...geometry.rotations import continuous_quats  # noqa: F401  (scene/mocap.py reads it from here)

# ---------------------------------------------------------------- rotation helpers

def _normalize(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n < 1e-12, 1.0, n)


def source_fps(frame_time):
    """Frames per second of a BVH frame time, snapped to a whole rate when the file rounded it
    (``0.0083333`` → 120)."""
    fps = 1.0 / frame_time
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) < 1e-4 * fps else fps


def resample(rotations, translations, src_fps, dst_fps):
    """Resample per-frame local rotations (F×J×3×3) and translations (F×J×3) from ``src_fps`` to
    ``dst_fps``: frames at k/dst_fps over the clip's duration, rotations by slerp, positions linearly."""
    F = rotations.shape[0]
    if abs(src_fps - dst_fps) < 1e-9 * dst_fps or F == 1:
        return rotations, translations
    duration = (F - 1) / src_fps
    n = int(np.floor(duration * dst_fps + 1e-3)) + 1
    x = np.arange(n) / dst_fps * src_fps
    i0 = np.minimum(np.floor(x).astype(int), F - 1)
    i1 = np.minimum(i0 + 1, F - 1)
    t = (x - i0)[:, None]
    q = mat_to_quat(rotations)
    R = quat_to_mat(slerp(q[i0], q[i1], np.broadcast_to(t, (n, rotations.shape[1]))))
    T = translations[i0] * (1 - t[..., None]) + translations[i1] * t[..., None]
    return R, T


# ---------------------------------------------------------------- retargeting

@dataclass
class Retargeted:
    rotations: np.ndarray          # (F, J, 3, 3) target local rotations (relative to its rest pose)
    root_translation: np.ndarray   # (F, 3) offset of the target root from its rest position
    fps: float
    mapping: dict                  # target joint name → source joint name
    roles: dict                    # role → (target name, source name)
    leg_ratio: float
    source_convention: str
    target_convention: str
    source_up: str = "+Y"          # the file's up axis as detected ("+Y", "+Z", …)
    source_units: str = None       # the file's units as detected from the leg length
    warnings: list = field(default_factory=list)

    @property
    def n_frames(self):
        return self.rotations.shape[0]


def _bone_ends(skels, roles_pair, common):
    """Per role, for both skeletons: the rest vector its bone points along — to the joint of the next common
    role that is not on top of it in either skeleton (zero-length roots), else its tail, else the child that
    continues it. Returns two dicts role → vector; a role with no direction in one skeleton is left out."""
    eps = [1e-3 * bone_roles.skeleton_height(sk) for sk in skels]
    kids = [sk.children() for sk in skels]
    out = ({}, {})
    for r in common:
        js = [rl[r] for rl in roles_pair]

        def ok(k, point):
            return np.linalg.norm(point - skels[k].rest[js[k]]) > eps[k]
        nxt = next((n for n in NEXT[r] if n in common
                    and all(ok(k, skels[k].rest[roles_pair[k][n]]) for k in (0, 1))), None)
        if nxt is not None:
            for k in (0, 1):
                out[k][r] = skels[k].rest[roles_pair[k][nxt]] - skels[k].rest[js[k]]
            continue
        for k in (0, 1):
            sk, j = skels[k], js[k]
            if not np.isnan(sk.tails[j]).any() and ok(k, sk.tails[j]):
                out[k][r] = sk.tails[j] - sk.rest[j]
            elif kids[k][j]:
                c = _continuation_child(sk, kids[k], j)
                if ok(k, sk.rest[c]):
                    out[k][r] = sk.rest[c] - sk.rest[j]
    return out


def _continuation_child(skel, children, j):
    p = skel.parents[j]
    incoming = skel.rest[j] - skel.rest[p] if p >= 0 else np.array([0.0, 1.0, 0.0])
    return max(children[j], key=lambda c: np.dot(_normalize(skel.rest[c] - skel.rest[j]), _normalize(incoming)))


def rest_corrections(src, s_roles, target, t_roles, common):
    """{role: C}: the fixed rotation taking the target's rest bone onto the source's (see the module doc)."""
    s_ends, t_ends = _bone_ends((src, target), (s_roles, t_roles), common)
    C = {}
    for r in common:
        if r not in s_ends or r not in t_ends:
            C[r] = np.eye(3)
            continue
        pair = {"hips": ("thigh", "shin"), "chest": ("upper_arm", "clavicle")}.get(r)
        second = None
        for limb in pair or ():
            lr = (f"{limb}.L", f"{limb}.R")
            if all(x in common for x in lr):
                second = tuple(sk.rest[rl[lr[0]]] - sk.rest[rl[lr[1]]]
                               for sk, rl in ((target, t_roles), (src, s_roles)))
                break
        if second is not None:
            C[r] = align_two(t_ends[r], second[0], s_ends[r], second[1])
        else:
            C[r] = swing(t_ends[r], s_ends[r])
    return C


def _target_followers(target, t_roles, s_map, common):
    """{target joint: leader target joint}: target bones that copy another bone's motion because the source
    has one generic bone for several of the target's (fingers, toes)."""
    out = {}
    for r, leader in s_map.followers.items():
        if r in t_roles and r not in common and leader in common:
            out[t_roles[r]] = t_roles[leader]
    children = target.children()
    for s in SIDES:
        toe, foot = t_roles.get(f"toe.{s}"), t_roles.get(f"foot.{s}")
        if f"toe.{s}" in common and foot is not None:
            for c in children[foot]:
                if c != toe and c not in t_roles.values():
                    out[c] = toe
    return out


def _moving(R, T, tol_deg=0.5, tol_t=1e-4):
    """(J,) bool: joints whose local rotation or translation changes over the clip (or leaves the rest)."""
    ang = np.degrees(angle_between(R, np.eye(3)))             # (F, J)
    moved = ang.max(axis=0) > tol_deg
    if T.shape[0] > 1:
        span = np.linalg.norm(T - T[:1], axis=-1).max(axis=0)
        scale = max(float(np.linalg.norm(T[0], axis=-1).max()), 1e-9)
        moved |= span > tol_t * scale
    return moved


def _warnings(label, clip, src, s_roles, common, t_roles):
    """Unmapped source bones that carry motion no mapped bone passes on, and body parts the clip lacks."""
    children = src.children()
    mapped = {s_roles[r] for r in common}
    moving = _moving(clip.rotations, clip.translations)
    has_mapped_below = np.zeros(len(clip.names), bool)
    for j in range(len(clip.names) - 1, -1, -1):
        has_mapped_below[j] = any(c in mapped or has_mapped_below[c] for c in children[j])
    lost = [clip.names[j] for j in range(len(clip.names)) if j not in mapped and moving[j] and not has_mapped_below[j]]
    out = []
    if lost:
        out.append(f"{label}: bones with no counterpart on the character (their motion is not transferred): "
                   f"{', '.join(lost)}.")
    parts = {"legs": ("thigh.L", "thigh.R"), "arms": ("upper_arm.L", "upper_arm.R"), "head": ("head",),
             "spine": ("chest",)}
    absent = [p for p, rs in parts.items() if any(r in t_roles for r in rs) and not any(r in common for r in rs)]
    if absent:
        out.append(f"{label}: the clip has no {' or '.join(absent)} the character's could follow (they keep "
                   "their rest pose).")
    return out


def retarget(clip, target, fps=None, progress=None):
    """Retarget ``clip`` (a :class:`bvh.BVHClip`) onto ``target`` (a :class:`Skeleton`), at ``fps``
    (the clip's own rate when None). Returns :class:`Retargeted`; unmapped bones that carry motion are
    named in its warnings, a skeleton that cannot be mapped at all raises :class:`InputError`."""
    label = clip.source or "the motion file"
    up, U = bone_roles.detect_up(Skeleton.from_clip(clip))
    if up != "+Y":
        clip = bvh_mod.reoriented(clip, U)
    src = Skeleton.from_clip(clip)
    s_map, t_map = assign_roles(src), assign_roles(target)
    s_roles, t_roles = s_map.roles, t_map.roles
    common = [r for r in ROLES if r in s_roles and r in t_roles]
    if "hips" not in common or len(common) < 3:
        raise InputError(f"{label}: its skeleton could not be matched to a humanoid (bones: "
                         f"{', '.join(clip.names[:12])}{'…' if len(clip.names) > 12 else ''}).")
    warnings = _warnings(label, clip, src, s_roles, common, t_roles)

    if progress:
        progress(0.1, "Resampling")
    src_fps = source_fps(clip.frame_time)
    dst_fps = src_fps if fps is None else float(fps)
    R_loc, T_loc = resample(clip.rotations, clip.translations, src_fps, dst_fps)
    Rw, Pw = bvh_mod.forward(clip, R_loc, T_loc)
    F = R_loc.shape[0]

    C = rest_corrections(src, s_roles, target, t_roles, common)
    followers = _target_followers(target, t_roles, s_map, common)
    t_role_of = {t_roles[r]: r for r in common}
    J = len(target.names)
    D = np.empty((F, J, 3, 3))
    for j, r in t_role_of.items():
        D[:, j] = Rw[:, s_roles[r]] @ C[r]
    for j in range(J):
        if j in t_role_of:
            continue
        if j in followers:
            D[:, j] = D[:, followers[j]]
        else:
            p = target.parents[j]
            D[:, j] = D[:, p] if p >= 0 else np.eye(3)
    R_out = np.empty_like(D)
    R_out[:, 0] = D[:, 0]
    par = target.parents[1:]
    R_out[:, 1:] = np.swapaxes(D[:, par], -1, -2) @ D[:, 1:]

    if progress:
        progress(0.8, "Root motion")
    ls, lt = skeleton_mod.leg_length(src, s_roles), skeleton_mod.leg_length(target, t_roles)
    units, _ = skeleton_mod.detect_units(ls)
    if ls and lt:
        ratio = lt / ls
    else:
        hs = np.nanmax(src.rest[:, 1]) - np.nanmin(src.rest[:, 1])
        ht = np.nanmax(target.rest[:, 1]) - np.nanmin(target.rest[:, 1])
        ratio = ht / max(hs, 1e-9)
        warnings.append(f"{label}: legs not found on both skeletons; root motion scaled by overall height.")
    hips_s = Pw[:, s_roles["hips"]]
    hips_t = target.rest[t_roles["hips"]]
    disp = ratio * (hips_s - hips_s[0])
    feet = [r for r in common if r.startswith(("foot.", "toe."))]
    if feet:
        floor_s = Pw[:, [s_roles[r] for r in feet], 1].min()
        floor_t = target.rest[[t_roles[r] for r in feet], 1].min()
        disp[:, 1] += floor_t + ratio * (hips_s[0, 1] - floor_s) - hips_t[1]
    # the root joint carries the hips' displacement (they move together when the root is unmapped)
    root_world = hips_t + disp
    if t_roles["hips"] != 0:
        root_translation = root_world - hips_t
    else:
        root_translation = root_world - target.rest[0]
    mapping = {target.names[t_roles[r]]: clip.names[s_roles[r]] for r in common}
    roles = {r: (target.names[t_roles[r]], clip.names[s_roles[r]]) for r in common}
    if progress:
        progress(1.0, "Retargeted")
    return Retargeted(R_out, root_translation, dst_fps, mapping, roles, float(ratio), s_map.naming, t_map.naming,
                      up, units, warnings)

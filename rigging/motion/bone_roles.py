"""Which joint of a humanoid skeleton plays which role (hips, thigh.L, forearm.R, index2.L, …), no bpy.

One rule for every naming: the skeleton's *structure* decides — hierarchy and rest geometry, in a Y-up
frame — and names only help where the structure is ambiguous:

- hips: the first joint with three long branches (two legs going down, the upper body going up);
- spine: the chain upwards from the hips; the chest is the spine joint that carries the arms, the head the
  chain's end (or a joint named "head"); the neck is what lies between (one or two joints);
- arms: every long branch off the spine chain, in any rest pose (T, A, or hanging at the sides); along an
  arm, the upper arm and the forearm are the two about equally long segments that make most of it, the
  clavicle is what comes before, the hand the joint after them;
- legs: the two long branches of the hips going down: thigh, knee halfway, foot near the floor, toe.

So a joint called "LeftShoulder" is the clavicle when its child is the upper arm (Mixamo, CMU) and the
upper arm when its child is the elbow (Biovision, SMPL) — whatever the word says. Unambiguous limb words
("ForeArm", "Elbow", "UpLeg", "Knee", "Collar", …) then correct the geometry where a chain is ambiguous
(twist bones, short clavicles). Sides come from name markers (Left/L/_l/.L), else the X position.

Fingers: the hand's child chains; the thumb is the chain that leaves the hand at the widest angle, the others
are ordered by their distance from it (index … pinky); a chain that starts near the wrist begins with a
metacarpal (segment 0). A hand with one finger chain besides the thumb (CMU) has generic ``palm`` /
``fingers`` roles, expanded onto the middle finger with the other fingers following it.
"""

import numpy as np

from ...geometry.rotations import swing
from .skeleton import CORE, LIMB_WORDS, MIXAMO_NAMES, SIDES, RoleMap, name_side, naming, word


# ---------------------------------------------------------------- geometry

def _subtree_extents(skel):
    pts = np.where(np.isnan(skel.tails), skel.rest, skel.tails)
    lo = np.minimum(skel.rest[:, 1], pts[:, 1]).copy()
    hi = np.maximum(skel.rest[:, 1], pts[:, 1]).copy()
    for j in range(len(skel.names) - 1, 0, -1):
        p = skel.parents[j]
        lo[p] = min(lo[p], lo[j])
        hi[p] = max(hi[p], hi[j])
    return lo, hi


def _reach(skel, children):
    """(J,) longest path length from each joint down its subtree (End Sites included)."""
    J = len(skel.names)
    out = np.zeros(J)
    for j in range(J - 1, -1, -1):
        t = skel.tails[j]
        best = 0.0 if np.isnan(t).any() else float(np.linalg.norm(t - skel.rest[j]))
        for c in children[j]:
            best = max(best, out[c] + float(np.linalg.norm(skel.rest[c] - skel.rest[j])))
        out[j] = best
    return out


def _subtree(children, j):
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(children[k])
    return out


def _chain(start, children, key):
    """Follow from ``start`` down the child that maximises ``key`` until a leaf."""
    out = [start]
    while children[out[-1]]:
        out.append(max(children[out[-1]], key=key))
    return out


def _outgoing_length(skel, children, j):
    if children[j]:
        return max(np.linalg.norm(skel.rest[c] - skel.rest[j]) for c in children[j])
    t = skel.tails[j]
    return 0.0 if np.isnan(t).any() else float(np.linalg.norm(t - skel.rest[j]))


def skeleton_height(skel):
    lo, hi = _subtree_extents(skel)
    return max(hi[0] - lo[0], 1e-9)


def _find_hips(skel, children, reach, H):
    j = 0
    for j in range(len(skel.names)):      # parents first: the first joint with three long branches
        if sum(reach[c] + np.linalg.norm(skel.rest[c] - skel.rest[j]) > 0.2 * H for c in children[j]) >= 3:
            return j
    hips = 0
    while len(children[hips]) == 1:
        hips = children[hips][0]
    return hips


def _even_split(P, chain, end_i, prefer_late=True):
    """(u, e): the joints along ``chain[:end_i + 1]`` that split it into two about equally long segments
    u→e and e→end making most of it (upper arm and forearm; thigh and shin); near-ties go to the later u
    (a twist bone or hip joint before the real start). None when no split covers most of the chain."""
    dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P[chain], axis=0), axis=1))])
    best = None
    for u in range(end_i - 1):
        for e in range(u + 1, end_i):
            a, b = dist[e] - dist[u], dist[end_i] - dist[e]
            if a < 1e-9 or b < 1e-9 or a + b < 0.6 * dist[end_i]:
                continue
            cost = abs(a - b) / (a + b) - (0.05 * u / end_i if prefer_late else 0.0)
            if best is None or cost < best[0] - 1e-9:
                best = (cost, u, e)
    return None if best is None else best[1:]


def _is_twist_leaf(skel, children, j, c, nxt):
    """A leaf child ``c`` of ``j`` that lies on the bone j → nxt (a twist bone), not off it (a thumb)."""
    if children[c] or nxt is None:
        return False
    P = skel.rest
    d = P[nxt] - P[j]
    L = np.linalg.norm(d)
    if L < 1e-9:
        return False
    t = (P[c] - P[j]) @ d / L ** 2
    off = np.linalg.norm(P[c] - P[j] - t * d)
    return 0.05 < t < 0.98 and off < 0.15 * L


def _arm_roles(skel, children, chain, H):
    """(clavicle, upper_arm, forearm, hand) chain indices (clavicle None) of an arm chain, or None.

    The hand is the first joint past the shoulder that branches (fingers, thumb; a twist bone lying along
    the forearm does not count), else the last real bone of the chain; the upper arm and forearm then
    split the way to it evenly, the clavicle is what comes before."""
    P = skel.rest
    hand_i = None
    for i in range(2, len(chain)):
        j = chain[i]
        nxt = chain[i + 1] if i + 1 < len(chain) else None
        if sum(not _is_twist_leaf(skel, children, j, c, nxt) for c in children[j]) >= 2:
            hand_i = i
            break
    if hand_i is None:
        long = [i for i, j in enumerate(chain) if _outgoing_length(skel, children, j) > 0.02 * H]
        hand_i = long[-1] if long else len(chain) - 1

        def seg(i):
            return np.linalg.norm(P[chain[i]] - P[chain[i - 1]])
        # a short last bone after the forearm is the hand's own (SMPL's wrist → hand): the wrist is the hand
        if hand_i >= 3 and seg(hand_i) < 0.5 * seg(hand_i - 1):
            hand_i -= 1
    if hand_i < 2:
        return None
    split = _even_split(P, chain, hand_i)
    if split is None:
        return None
    ua, fa = split
    return (0 if ua > 0 else None), ua, fa, hand_i


def _leg_roles(skel, children, chain, lo):
    """(thigh, shin, foot) chain indices of a leg chain, or None: the foot is the first joint near the floor,
    the thigh and shin split the way to it evenly (a CMU hip joint before the thigh is left out)."""
    P = skel.rest
    top, bottom = P[chain[0], 1], lo[chain[0]]
    hl = top - bottom
    foot_c = [i for i, j in enumerate(chain) if i >= 1 and P[j, 1] <= bottom + 0.15 * hl]
    if not foot_c:
        return None
    foot_i = foot_c[0]
    split = _even_split(P, chain, foot_i) if foot_i >= 2 else None
    if split is None:
        return (foot_i - 1, None, foot_i) if foot_i >= 1 else None
    return split[0], split[1], foot_i


def _apply_words(skel, chain, seg, limb):
    """Unambiguous limb words override the geometric choice within the chain (role → chain index)."""
    words = [word(skel.names[j]) for j in chain]
    named = {}
    for i, w in enumerate(words):
        for role, ws in LIMB_WORDS.items():
            if w in ws and role in seg and role not in named:
                named[role] = i
    if not named:
        return seg
    out = dict(seg)
    out.update(named)
    order = ("clavicle", "upper_arm", "forearm", "hand") if limb == "arm" else ("thigh", "shin", "foot")
    # the chain must stay in order; a word that breaks it is not trusted
    idx = [out[r] for r in order if out.get(r) is not None]
    return out if idx == sorted(idx) and len(set(idx)) == len(idx) else seg


def _fingers(skel, children, hand, side, reach, H):
    """Finger roles (role → joint) from the hand's child chains."""
    P = skel.rest
    chains = [_chain(c, children, key=lambda j: reach[j]) for c in children[hand]]
    # a finger is a chain of bones (or one bone with an End Site); a lone joint on the hand is a prop
    chains = [ch for ch in chains if reach[ch[0]] + np.linalg.norm(P[ch[0]] - P[hand]) > 0.01 * H
              and (len(ch) >= 2 or not np.isnan(skel.tails[ch[0]]).any())]
    chains = sorted(chains, key=lambda ch: -reach[ch[0]])[:5]
    if not chains:
        return {}

    def tip(ch):
        t = skel.tails[ch[-1]]
        return P[ch[-1]] if np.isnan(t).any() else t

    def split(ch):
        """(metacarpal or None, phalanges): a chain whose first joint is near the wrist starts with a metacarpal."""
        if len(ch) >= 2:
            d0 = np.linalg.norm(P[ch[0]] - P[hand])
            d1 = np.linalg.norm(P[ch[1]] - P[hand])
            if d0 < 0.5 * d1:
                return ch[0], ch[1:]
        return None, ch

    def generic(ch, out):  # one chain for all four fingers (CMU, SMPL's hand joint): generic palm / fingers
        meta, phal = split(ch)
        if meta is not None:
            out[f"palm.{side}"] = meta
        if phal:
            out[f"fingers.{side}"] = phal[0]
        return out
    if len(chains) == 1:
        return generic(chains[0], {})
    tips = np.array([tip(ch) for ch in chains])
    if len(chains) == 2:  # the thumb is the shorter
        thumb = int(np.argmin([reach[ch[0]] + np.linalg.norm(P[ch[0]] - P[hand]) for ch in chains]))
    else:  # the thumb's tip lies farthest from the others'
        thumb = int(np.argmax([np.linalg.norm(tips[i] - np.delete(tips, i, axis=0).mean(axis=0))
                               for i in range(len(chains))]))
    out = {}
    for k, j in enumerate(chains[thumb][:3]):
        out[f"thumb{k + 1}.{side}"] = j
    others = [ch for i, ch in enumerate(chains) if i != thumb]
    if len(others) == 1:
        return generic(others[0], out)
    # the knuckles lie in a row: index next to the thumb, pinky at the far end
    knuckles = np.array([P[split(ch)[1][0]] for ch in others])
    centred = knuckles - knuckles.mean(axis=0)
    axis = np.linalg.svd(centred)[2][0]
    if (tips[thumb] - knuckles.mean(axis=0)) @ axis > 0:
        axis = -axis
    order = np.argsort(centred @ axis)
    names = ("index", "middle", "ring", "pinky")[:len(others)] if len(others) <= 4 else ("index", "middle", "ring", "pinky")
    for name, i in zip(names, order):
        meta, phal = split(others[i])
        if meta is not None:
            out[f"{name}0.{side}"] = meta
        for k, j in enumerate(phal[:3]):
            out[f"{name}{k + 1}.{side}"] = j
    return out


def structural_roles(skel):
    """Roles of a humanoid skeleton (Y-up) from its hierarchy, rest geometry and limb words."""
    children = skel.children()
    P = skel.rest
    lo, hi = _subtree_extents(skel)
    H = max(hi[0] - lo[0], 1e-9)
    reach = _reach(skel, children)
    hips = _find_hips(skel, children, reach, H)
    roles = {"hips": hips}
    hy = P[hips, 1]
    legs = [c for c in children[hips] if hy - lo[c] > 0.3 * H and hi[c] - hy < 0.15 * H]
    ups = [c for c in children[hips] if c not in legs and hi[c] - hy > 0.15 * H]
    if not ups:
        return roles
    spine_root = max(ups, key=lambda c: hi[c])
    spine = _chain(spine_root, children, key=lambda c: hi[c])
    # a joint named "head" on the spine chain ends it (whatever hangs above it is the head's)
    named_head = [k for k, s in enumerate(spine) if word(skel.names[s]) == "head"]
    # arms: long branches off the spine chain (any rest pose: T, A or hanging at the sides)
    arms, chest = [], None
    for k, s in enumerate(spine):
        if named_head and k >= named_head[0]:
            break
        for c in children[s]:
            if k + 1 < len(spine) and c == spine[k + 1]:
                continue
            if reach[c] + np.linalg.norm(P[c] - P[s]) > 0.25 * H:
                arms.append((s, c))
    if arms:
        chest = arms[0][0]
        roles["chest"] = chest
        ci = spine.index(chest)
        between = spine[:ci]
        if between:
            roles["spine"] = between[0]
        if len(between) >= 2:
            roles["spine1"] = between[max(1, len(between) // 2)]
        upper = spine[ci + 1:]
    else:
        upper = spine[len(spine) // 2:]
    if upper:
        if named_head and spine[named_head[0]] in upper:
            head = spine[named_head[0]]
        else:
            # a head carrying a face rig branches into many bones; otherwise it is the last real bone
            branching = [j for j in upper[1:] if len(children[j]) >= 3]
            heads = [j for j in upper if _outgoing_length(skel, children, j) >= 0.04 * H]
            head = branching[0] if branching else heads[-1] if heads else upper[-1]
        roles["head"] = head
        necks = upper[:upper.index(head)]
        if necks:
            roles["neck"] = necks[0]
        if len(necks) >= 2:
            roles["neck1"] = necks[1]

    forward = np.array([0.0, 0.0, 1.0])
    leg_chains = [_chain(c, children, key=lambda j: -lo[j]) for c in legs]
    toe_dirs = []
    for chain in leg_chains:
        feet = [j for j in chain if P[j, 1] <= lo[chain[0]] + 0.15 * (P[chain[0], 1] - lo[chain[0]])]
        if len(feet) >= 2:
            d = P[feet[-1]] - P[feet[0]]
            d[1] = 0
            if np.linalg.norm(d) > 1e-6:
                toe_dirs.append(d / np.linalg.norm(d))
        elif feet and not np.isnan(skel.tails[feet[0]]).any():
            d = skel.tails[feet[0]] - P[feet[0]]
            d[1] = 0
            if np.linalg.norm(d) > 1e-6:
                toe_dirs.append(d / np.linalg.norm(d))
    if toe_dirs:
        f = np.mean(toe_dirs, axis=0)
        if np.linalg.norm(f) > 1e-6:
            forward = f / np.linalg.norm(f)
    left_axis = np.cross([0.0, 1.0, 0.0], forward)

    def side_of(chain_root, sub):
        s = name_side(skel.names[chain_root])
        if s is None:
            x = np.dot(P[sub].mean(axis=0) - P[hips], left_axis)
            s = "L" if x > 0 else "R"
        return s

    for chain in leg_chains:
        side = side_of(chain[0], _subtree(children, chain[0]))
        seg = _leg_roles(skel, children, chain, lo)
        if seg is None:
            continue
        thigh_i, shin_i, foot_i = seg
        seg = _apply_words(skel, chain, {"thigh": thigh_i, "shin": shin_i, "foot": foot_i}, "leg")
        for r in ("thigh", "shin", "foot"):
            if seg.get(r) is not None:
                roles[f"{r}.{side}"] = chain[seg[r]]
        foot = chain[seg["foot"]]
        toes = children[foot]
        if len(toes) >= 3:  # one bone per toe: the middle one stands for the toes
            roles[f"toe.{side}"] = sorted(toes, key=lambda j: np.dot(P[j], left_axis))[len(toes) // 2]
        elif seg["foot"] + 1 < len(chain):
            roles[f"toe.{side}"] = chain[seg["foot"] + 1]

    for s, c in arms:
        sub = _subtree(children, c)
        side = side_of(c, sub)
        chain = _chain(c, children, key=lambda j: reach[j])
        seg = _arm_roles(skel, children, chain, H)
        if seg is None:
            continue
        cl, ua, fa, hd = seg
        seg = _apply_words(skel, chain, {"clavicle": cl, "upper_arm": ua, "forearm": fa, "hand": hd}, "arm")
        for r in ("clavicle", "upper_arm", "forearm", "hand"):
            if seg.get(r) is not None:
                roles[f"{r}.{side}"] = chain[seg[r]]
        roles.update(_fingers(skel, children, chain[seg["hand"]], side, reach, H))
    return roles


def _expand_generic(roles):
    """Generic palm / fingers bones stand in for the middle finger; the other fingers follow it."""
    followers = {}
    for s in SIDES:
        for generic, k in (("palm", 0), ("fingers", 1)):
            j = roles.pop(f"{generic}.{s}", None)
            if j is None:
                continue
            if f"middle{k}.{s}" not in roles:
                roles[f"middle{k}.{s}"] = j
                for f in ("index", "ring", "pinky"):
                    followers[f"{f}{k}.{s}"] = f"middle{k}.{s}"
    return followers


def assign_roles(skel):
    """:class:`RoleMap` of a skeleton given in a Y-up frame."""
    roles = structural_roles(skel)
    followers = _expand_generic(roles)
    return RoleMap(roles, naming(skel), followers)


# ---------------------------------------------------------------- up axis and units

_UP_CANDIDATES = (("+Y", (0, 1, 0)), ("+Z", (0, 0, 1)), ("-Z", (0, 0, -1)), ("-Y", (0, -1, 0)),
                  ("+X", (1, 0, 0)), ("-X", (-1, 0, 0)))


def detect_up(skel):
    """(label, U): the file's up axis and the rotation taking it to +Y, judged from the rest hips-to-head
    vector of the structure found with each candidate axis up (the one that finds the most of the body)."""
    best = None
    for rank, (label, axis) in enumerate(_UP_CANDIDATES):
        U = swing(np.asarray(axis, float), np.array([0.0, 1.0, 0.0]))
        sk = skel.rotated(U) if label != "+Y" else skel
        roles = structural_roles(sk)
        found = sum(r in roles for r in CORE)
        rise = 0.0
        if "head" in roles:
            v = sk.rest[roles["head"]] - sk.rest[roles["hips"]]
            rise = v[1] / max(np.linalg.norm(v), 1e-12)
        score = (found + 2 * rise, -rank)
        if best is None or score > best[0]:
            best = (score, label, U)
    return best[1], best[2]


def engine_names(skel, naming="mixamo", prefix="mixamorig:"):
    """{bone name: engine name} for every bone: Mixamo's names for the roles, the prefix before the rest."""
    if naming != "mixamo":
        raise ValueError(f"unknown engine naming {naming!r}")
    roles = assign_roles(skel).roles
    by_joint = {j: MIXAMO_NAMES[r] for r, j in roles.items() if r in MIXAMO_NAMES}
    return {n: prefix + by_joint.get(j, n) for j, n in enumerate(skel.names)}

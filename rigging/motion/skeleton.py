"""The skeleton vocabulary of motion retargeting (no bpy): the roles a humanoid joint can play, the
skeleton record, what joint names say (side, limb words, the naming family), file units from the leg length and
the engine names of the roles. ``bone_roles`` decides which joint plays which role."""

import re
from dataclasses import dataclass

import numpy as np

SIDES = ("L", "R")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")
CENTRE_ROLES = ("hips", "spine", "spine1", "chest", "neck", "neck1", "head")
LIMB_ROLES = ("thigh", "shin", "foot", "toe", "clavicle", "upper_arm", "forearm", "hand")
FINGER_ROLES = tuple(f"{f}{k}" for f in FINGERS for k in range(4) if not (f == "thumb" and k == 0))
ROLES = CENTRE_ROLES + tuple(f"{r}.{s}" for s in SIDES for r in LIMB_ROLES + FINGER_ROLES)
CORE = ("hips", "thigh.L", "thigh.R", "shin.L", "shin.R", "upper_arm.L", "upper_arm.R", "forearm.L",
        "forearm.R", "head")

# Which role a role's bone points to: the first of these both skeletons have (else the bone's tail).
NEXT = {
    "hips": ("spine", "spine1", "chest", "neck", "neck1", "head"),
    "spine": ("spine1", "chest", "neck", "neck1", "head"),
    "spine1": ("chest", "neck", "neck1", "head"),
    "chest": ("neck", "neck1", "head"),
    "neck": ("neck1", "head"),
    "neck1": ("head",),
    "head": (),
}
for _s in SIDES:
    NEXT.update({
        f"thigh.{_s}": (f"shin.{_s}", f"foot.{_s}"), f"shin.{_s}": (f"foot.{_s}",), f"foot.{_s}": (f"toe.{_s}",),
        f"toe.{_s}": (), f"clavicle.{_s}": (f"upper_arm.{_s}", f"forearm.{_s}", f"hand.{_s}"),
        f"upper_arm.{_s}": (f"forearm.{_s}", f"hand.{_s}"), f"forearm.{_s}": (f"hand.{_s}",),
        f"hand.{_s}": tuple(f"{f}{k}.{_s}" for k in (0, 1) for f in ("middle", "ring", "index")),
    })
    for _f in FINGERS:
        for _k in range(0 if _f != "thumb" else 1, 4):
            NEXT[f"{_f}{_k}.{_s}"] = tuple(f"{_f}{m}.{_s}" for m in range(_k + 1, 4))


@dataclass
class Skeleton:
    names: list
    parents: np.ndarray      # (J,), parents first, root -1
    rest: np.ndarray         # (J, 3) world rest positions, Y-up, facing +Z
    tails: np.ndarray        # (J, 3) world rest tail of each joint, NaN where unknown

    @classmethod
    def from_clip(cls, clip):
        return cls(list(clip.names), np.asarray(clip.parents), clip.rest_positions(), clip.rest_tails())

    @classmethod
    def from_character(cls, character):
        tails = getattr(character, "joint_tails", None)
        rest = np.asarray(character.rest_joints, dtype=np.float64)
        tails = np.full_like(rest, np.nan) if tails is None else np.asarray(tails, dtype=np.float64)
        return cls(list(character.joint_names), np.asarray(character.parents), rest, tails)

    def children(self):
        ch = [[] for _ in self.names]
        for j, p in enumerate(self.parents):
            if p >= 0:
                ch[p].append(j)
        return ch

    def rotated(self, U):
        """The same skeleton with every point turned by the rotation ``U``."""
        return Skeleton(list(self.names), self.parents, self.rest @ U.T, self.tails @ U.T)


@dataclass
class RoleMap:
    roles: dict          # role → joint index
    naming: str          # which naming the names look like ("mixamo", "cmu", "joint-named", … or "unnamed")
    followers: dict      # role → role whose motion it copies where a skeleton has only a generic bone


# ---------------------------------------------------------------- names

def strip_namespace(name):
    return name.rsplit(":", 1)[-1].rsplit("|", 1)[-1]


def name_side(name):
    """'L', 'R' or None from a bone name's side marker."""
    n = strip_namespace(name)
    low = n.lower()
    if "left" in low:
        return "L"
    if "right" in low:
        return "R"
    m = re.search(r"(?:^|[._\-\s])([lr])(?:$|[._\-\s\d])", n, re.IGNORECASE) or re.match(r"^([LR])[A-Z]", n)
    if m:
        return m.group(1).upper()
    m = re.search(r"[a-z]([LR])\d*$", n)      # camelCase tail: "thighL", "armR2"
    if m:
        return m.group(1)
    m = re.match(r"^([lr])(hand|fingers|thumb|wrist|collar|shldr|humerus|radius|femur|tibia|foot|toes)$", low)
    return m.group(1).upper() if m else None


def word(name):
    """A bone name without namespace and side marker, lower case letters and digits only."""
    n = strip_namespace(name)
    n = re.sub(r"(?i)left|right", "", n)
    n = re.sub(r"(?:^|(?<=[._\-\s]))[lLrR](?=$|[._\-\s])", "", n)
    n = re.sub(r"^[LR](?=[A-Z])", "", n)
    n = re.sub(r"(?<=[a-z])[LR]\d*$", "", n)
    w = re.sub(r"[^a-z0-9]", "", n.lower())
    m = re.match(r"^[lr](hand|fingers|thumb|wrist|collar|shldr|humerus|radius|femur|tibia|foot|toes)$", w)
    return m.group(1) if m else w


# limb words that name one role whatever the naming; "shoulder" and "hip" are left to the chain
LIMB_WORDS = {
    "clavicle": {"collar", "clavicle", "clav"},
    "upper_arm": {"arm", "uparm", "upperarm", "upperarm01", "humerus", "shldr"},
    "forearm": {"forearm", "lowarm", "lowerarm", "lowerarm01", "elbow", "radius"},
    "thigh": {"upleg", "thigh", "upperleg", "upperleg01", "femur"},
    "shin": {"leg", "lowleg", "lowerleg", "lowerleg01", "knee", "calf", "shin", "tibia"},
    "foot": {"foot", "ankle"},
}

# names that tell a naming apart (reported only; roles never depend on it)
NAMINGS = (  # (label, words that all appear), first match wins
    ("mixamo", {"upleg", "forearm", "spine2"}),
    ("cmu", {"upleg", "lowerback", "forearm"}),
    ("smpl-x", {"knee", "elbow", "collar", "index1"}),
    ("smpl", {"knee", "elbow", "collar", "spine3"}),
    ("joint-named", {"knee", "elbow"}),
    ("unreal", {"calf", "lowerarm", "upperarm"}),
    ("mpfb2", {"upperleg01", "lowerarm01"}),
)


def naming(skel):
    words = {word(n) for n in skel.names}
    return next((label for label, need in NAMINGS if need <= words), "unnamed")


# metres per file unit, and how a user would say it
UNITS = (("metres", 1.0), ("centimetres", 0.01), ("millimetres", 0.001), ("inches", 0.0254),
         ("CMU units (1/0.45 inch)", 0.0254 / 0.45))
_ADULT_LEG_M = 0.8


def detect_units(leg_length):
    """(name, metres per unit) of a file from its rest leg length (hip to ankle), or (None, None)."""
    if not leg_length or leg_length <= 0:
        return None, None
    name, scale = min(UNITS, key=lambda u: abs(np.log(leg_length * u[1] / _ADULT_LEG_M)))
    return name, scale


def leg_length(skel, roles):
    lengths = []
    for s in SIDES:
        a, b, c = roles.get(f"thigh.{s}"), roles.get(f"shin.{s}"), roles.get(f"foot.{s}")
        if a is not None and c is not None:
            pts = [skel.rest[a]] + ([skel.rest[b]] if b is not None else []) + [skel.rest[c]]
            lengths.append(sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    return float(np.mean(lengths)) if lengths else None


# ---------------------------------------------------------------- engine names

def _mixamo_names():
    out = {"hips": "Hips", "spine": "Spine", "spine1": "Spine1", "chest": "Spine2", "neck": "Neck", "head": "Head"}
    for s, side in (("L", "Left"), ("R", "Right")):
        out.update({f"thigh.{s}": f"{side}UpLeg", f"shin.{s}": f"{side}Leg", f"foot.{s}": f"{side}Foot",
                    f"toe.{s}": f"{side}ToeBase", f"clavicle.{s}": f"{side}Shoulder", f"upper_arm.{s}": f"{side}Arm",
                    f"forearm.{s}": f"{side}ForeArm", f"hand.{s}": f"{side}Hand"})
        for f in FINGERS:
            for k in (1, 2, 3):
                out[f"{f}{k}.{s}"] = f"{side}Hand{f.capitalize()}{k}"
    return out


MIXAMO_NAMES = _mixamo_names()

"""How the product names body parts to a user: a joint or bone name as "left forearm", a list of parts as one
phrase, and the sentence for parts outside the photo. Shared by the person stage and the self-check."""

import re

import numpy as np

PARTS_NAMED = 3  # a warning names at most this many body parts (more reads as a list, not a place); chosen by hand

# joint-name keyword → body part (first match wins; the bone starting at a joint carries its name). "hips" comes
# before "hip": Mixamo's and the Unreal mannequin's root is "Hips", SMPL's "left_hip" starts the thigh
PART_WORDS = (
    (("pelvis", "root", "hips"), "hips"),
    (("toe", "foot", "ankle"), "foot"),
    (("lowerleg", "knee", "shin", "calf"), "lower leg"),
    (("upperleg", "thigh", "hip"), "thigh"),
    (("finger", "metacarpal", "thumb", "index", "pinky", "wrist", "hand"), "hand"),
    (("lowerarm", "elbow", "forearm"), "forearm"),
    (("upperarm", "shoulder"), "upper arm"),
    (("clavicle", "collar"), "shoulder"),
    (("neck",), "neck"),
    (("head", "eye", "jaw", "skull"), "head"),
    (("spine", "chest", "torso", "belly"), "torso"),
)


def body_part(joint_name):
    """A readable body part for a joint/bone name of Anny's (MPFB2) or SMPL's rig: "left forearm", "torso"."""
    n = joint_name.lower()
    side = ""
    if re.search(r"(\.|_)l$", n) or n.startswith("left") or n.startswith("l_"):
        side = "left "
    elif re.search(r"(\.|_)r$", n) or n.startswith("right") or n.startswith("r_"):
        side = "right "
    for words, part in PART_WORDS:
        if any(w in n for w in words):
            if part in ("hips", "torso", "neck", "head"):
                return part
            return side + part
    return n


def parts_phrase(parts, counts=None, top=PARTS_NAMED):
    """'the left forearm, torso and right hand' from part names (most affected first)."""
    if counts is not None:
        order = np.argsort(-np.asarray(counts), kind="stable")
        parts = [parts[i] for i in order]
    parts = list(dict.fromkeys(parts))[:top]
    if not parts:
        return "the body"
    if len(parts) == 1:
        return "the " + parts[0]
    return "the " + ", ".join(parts[:-1]) + " and " + parts[-1]


def group_parts(part_of_items):
    """(parts, counts) of an array of part names, most frequent first."""
    if len(part_of_items) == 0:
        return [], []
    names, counts = np.unique(np.asarray(part_of_items), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return [str(names[i]) for i in order], [int(counts[i]) for i in order]


def estimated_sentence(parts):
    """'The legs below the knees are outside the photo and were estimated.' for phrases naming body parts."""
    text = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    plural = len(parts) > 1 or text.split(" ")[1] in ("legs", "arms", "feet", "hands")
    return (f"{text[0].upper()}{text[1:]} {'are' if plural else 'is'} outside the photo and "
            f"{'were' if plural else 'was'} estimated.")

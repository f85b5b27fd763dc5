"""A face that can talk and blink: the jaw bone and the face shape keys, carried from the Anny body onto a character.

The shapes are authored once on the Anny topology (``rigging/body/face_shapes.py``). A character of the built-in
path is the fitted Anny body displaced, so each of its vertices near the head finds its body point (the closest
point on the body at the character's own phenotype, in the rest pose; the face is kept rigid by the surface
stage, so the distance is ~0 there) and takes the body's offsets at that point, scaled by the head's size
(the eye-to-eye distance against the template's). The jaw's weight comes the same way: the MPFB2 rig's share of
the head weight that belongs to the jaw, moved from ``head`` to the new ``jaw`` bone (appended last, a child of
``head``, identity in the photo pose). A character of another body model (the learned path's SMPL) has no Anny
correspondence: it is returned unchanged, with a warning.
"""

from dataclasses import replace

import numpy as np

from ..geometry.mesh import vertex_normals
from ..geometry.proximity import closest_points
from .body.face_shapes import load_face_shapes

JAW = "jaw"
HEAD = "head"
# Tuned numbers of the face stage:
NEAR_M = 0.005    # a character vertex this close to its body point takes the body's offsets in full (the face)
FAR_M = 0.02      # ...fading to none at this distance (hair, garments: they do not belong to the face)
REGION_PAD_M = 0.03  # only character vertices within this of the moving part of the body are searched
NECK_MARGIN_M = 0.005  # the rig's jaw weights reach the chest: nothing moves below neck01's head + this, all
                       # of it above neck02's head (smoothstep between)


def neck_fade(verts, neck01, neck02):
    """(V,) 0 below the neck's base (+ NECK_MARGIN_M), 1 from neck02 up: what a face shape may move."""
    lo, hi = neck01[1] + NECK_MARGIN_M, neck02[1]
    x = np.clip((np.asarray(verts)[:, 1] - lo) / (hi - lo), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _fade(distance):
    x = np.clip((FAR_M - distance) / (FAR_M - NEAR_M), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def face_correspondence(character, model, shapes):
    """(vertices, face, bary, fade, scale, offset): the searched character vertices, their Anny body faces and
    barycentrics, how much of the body's offsets each takes, the head scale and the body-to-character shift."""
    body, joints = model.shaped(_phenotype(character, model))
    names = list(model.joint_names)
    head_c = character.rest_joints[list(character.joint_names).index(HEAD)]
    offset = head_c - joints[names.index(HEAD)]
    body = body + offset
    eyes_t = model.sparse_blendshapes().head_template[[names.index("eye.L"), names.index("eye.R")]]
    eyes_c = character.rest_joints[[list(character.joint_names).index(n) for n in ("eye.L", "eye.R")]]
    scale = np.linalg.norm(eyes_c[0] - eyes_c[1]) / np.linalg.norm(eyes_t[0] - eyes_t[1])
    moving = body[shapes.vertex]
    lo, hi = moving.min(0) - REGION_PAD_M, moving.max(0) + REGION_PAD_M
    verts = np.asarray(character.rest_verts, dtype=np.float64)
    inside = np.nonzero(np.all((verts >= lo) & (verts <= hi), axis=1))[0]
    normals = vertex_normals(verts, np.asarray(character.faces))[inside]
    c = closest_points(body, model.faces, verts[inside], query_normals=normals)
    names_c = list(character.joint_names)
    neck = neck_fade(verts[inside], *(character.rest_joints[names_c.index(n)] for n in ("neck01", "neck02")))
    return inside, c.face, c.bary, _fade(c.distance) * neck, scale, offset


def _interp(per_vertex, faces, face, bary):
    """Barycentric interpolation of per-body-vertex values (V×…) at (face, bary)."""
    corners = per_vertex[faces[face]]                       # (N, 3, …)
    return np.einsum("nk,nk...->n...", bary, corners)


def _with_jaw_weights(character, inside, share):
    """Skin indices/weights with ``share`` of each vertex's head weight moved to the jaw (index J)."""
    idx = np.array(character.skin_indices, dtype=np.int64)
    w = np.array(character.skin_weights, dtype=np.float64)
    J = character.n_joints
    head = list(character.joint_names).index(HEAD)
    sub_i, sub_w = idx[inside], w[inside]
    h = np.where(sub_i == head, sub_w, 0.0).sum(1)
    jaw_w = h * share
    sub_w = np.where(sub_i == head, sub_w * (1.0 - share)[:, None], sub_w)
    # the jaw takes the slot of the smallest weight (an empty slot where there is one) if it outweighs it
    slot = np.argmin(sub_w, axis=1)
    rows = np.arange(len(inside))
    take = jaw_w > sub_w[rows, slot]
    sub_i[rows[take], slot[take]] = J
    sub_w[rows[take], slot[take]] = jaw_w[take]
    sub_w /= sub_w.sum(1, keepdims=True)
    idx[inside], w[inside] = sub_i, sub_w
    return idx.astype(np.int32), w.astype(np.float32)


def _close_blinks(keys, character, inside, face, bary, fade, shapes, faces, model, offset):
    """The blinks were solved on the template; another face shape leaves its lids a little apart (about a mm).
    Move the upper lid, by its own weight field, so its central margin meets the lower one exactly."""
    verts = np.asarray(character.rest_verts, dtype=np.float64)
    template_body = model.shaped(_phenotype(character, model))[0] + offset
    for side, key in (("L", "eyeBlinkLeft"), ("R", "eyeBlinkRight")):
        field = _interp(shapes.upper_lid_weight["LR".index(side)], faces, face, bary) * fade
        ends = []
        for lid in ("upper", "lower"):
            p = template_body[shapes.landmarks[f"lid_{lid}_{side}"]]
            ends.append(inside[np.argmin(np.linalg.norm(verts[inside] - p, axis=1))])
        u, l = ends
        d = keys[key].astype(np.float64)
        r = (verts[l] + d[l]) - (verts[u] + d[u])
        du, dl = field[np.searchsorted(inside, u)], field[np.searchsorted(inside, l)]
        if du - dl > 0.05:
            d[inside] += field[:, None] * (r / (du - dl))[None]
            keys[key] = d.astype(np.float32)


def _phenotype(character, model):
    shape = character.metadata.get("shape") or {}
    return model.phenotype_vector(**{k: float(v) for k, v in shape.items()}) if shape else model.zero_shape()


def add_face(character, model=None):
    """(Character with the jaw bone and ``shape_keys``, warnings). Needs a character of the Anny body."""
    if character.metadata.get("body_model") != "anny" or HEAD not in character.joint_names:
        return character, ["The face shape keys and the jaw bone are authored on the built-in body (Anny); this "
                           "character's body model has none, so it has neither."]
    if model is None:
        from .body.anny import load_anny

        model = load_anny()
    shapes = load_face_shapes()
    inside, face, bary, fade, scale, offset = face_correspondence(character, model, shapes)
    faces = np.asarray(model.faces)
    dense = shapes.dense(len(model.template))
    keys = {}
    for s, name in enumerate(shapes.names):
        d = np.zeros((character.n_verts, 3))
        d[inside] = _interp(dense[s], faces, face, bary) * (fade * scale)[:, None]
        keys[name] = d.astype(np.float32)
    _close_blinks(keys, character, inside, face, bary, fade, shapes, faces, model, offset)
    share = _interp(shapes.jaw_share, faces, face, bary) * fade
    idx, w = _with_jaw_weights(character, inside, share)
    head = list(character.joint_names).index(HEAD)
    head_t = model.sparse_blendshapes().head_template[list(model.joint_names).index(HEAD)]
    place = lambda p: character.rest_joints[head] + scale * (np.asarray(p) - head_t)
    jaw_head, jaw_tail = place(shapes.jaw_head), place(shapes.jaw_tail)
    extra = dict(rest_joints=np.vstack([character.rest_joints, jaw_head]),
                 parents=np.append(np.asarray(character.parents), head),
                 joint_names=list(character.joint_names) + [JAW], skin_indices=idx, skin_weights=w,
                 shape_keys={**(character.shape_keys or {}), **keys})
    if character.joint_tails is not None:
        extra["joint_tails"] = np.vstack([character.joint_tails, jaw_tail])
    else:
        from .character import default_tails

        tails = default_tails(character.rest_joints, character.parents)
        extra["joint_tails"] = np.vstack([tails, jaw_tail])
    if character.photo_pose is not None:
        extra["photo_pose"] = np.concatenate([character.photo_pose, np.eye(3)[None]])
    meta = dict(character.metadata)
    meta["face"] = {"shapes": list(shapes.names), "head_scale": float(scale), "source": "assets/face (MPFB2 default rig)"}
    extra["metadata"] = meta
    return replace(character, **extra), []

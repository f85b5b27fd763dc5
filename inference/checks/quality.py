"""Self-check of a finished character: numbers, warnings that name body parts, and a verdict.

``assess(character, mask=..., landmarks2d=..., visibility=...)`` measures a ``rigging.character.Character``
(any path: built-in or learned) and returns a plain dict for ``report.json``::

    {"verdict": "good" | "usable" | "poor", "numbers": {...}, "checks": {name: {...}}, "warnings": [...]}

What it measures, and why each check exists (each failure seen on real photos):

- **Rest pose vs the skeleton**: every vertex's distance to the nearest deform bone (the segment from a
  bone's head to its tail). Un-posing divides by each vertex's blended transform; where the weights mix
  bones that the photo pose turned far apart (arms crossed over a coat, hands in pockets) that transform is
  nearly singular and the vertex flies off: 2–4 m spikes, exploded sheets. ``far_pct`` is the share of
  vertices farther than 30 cm from every bone.
- **Edges**: the 99.9th-percentile and the longest edge of the rest mesh, edges stretched in the rest pose
  against the photo-pose mesh (the character re-posed by its own skin into the photo), and edges over 15 cm
  that tear a limb off.
- **Spikes**: vertices that stick out of their one-ring in the rest pose far more than in the photo pose (or
  more than 15 cm whatever the photo pose shows), and how far the worst one sticks out.
- **Width**: the rest mesh's left–right extent over its skeleton's (a garment blown sideways).
- **Silhouette**: IoU of the photo-pose character seen through the photo camera against the person mask.
- **Fit residuals**: the photo-pose joints projected through the camera against the person's landmarks
  (% of the person's height: the mean and the worst joint), and the fit's own mean landmark error when given.
- **Texture coverage**: the share of the surface the photo shows (the built-in path's ``seen_fraction``): a
  side view leaves the front and back to be filled in.
- **Estimated parts**: body parts that were outside the photo and estimated cap the verdict at "usable".

Every failed check gives a warning naming the body parts it concerns ("left forearm", "torso", …): a vertex
belongs to its dominant bone's part unless, in the photo pose, it lies far nearer another bone (its weights may
be what is wrong). The verdict is the worst of the checks: each has a limit for
``good`` and one for ``usable``; beyond that it is ``poor``. bpy-free, vectorised; ~0.1 s for 20 k vertices.
"""

import numpy as np

from ...geometry.camera import project
from .appearance import skin_hue_check, texture_checks
from .garment import hip_bulge_check, leg_gap_checks
from .pose import pose_checks
from ...geometry.mesh import unique_edges
from ...rigging.body.words import body_part, estimated_sentence, group_parts, parts_phrase
from .tuning import (ADVISORY, EDGE_PERCENTILE, FAR_M, LIMITS, LONG_EDGE_M, OWN_FAR_M, OWN_RATIO, OWN_SLACK_M,
                     SPIKE_ANY_M, SPIKE_FACTOR, SPIKE_M, STRETCH_MIN_M, STRETCH_RATIO, VISIBLE_MIN)

VERDICTS = ("poor", "usable", "good")

# BlazePose landmark index → joint names (bone heads) of the rigs we build: Anny/MPFB2, SMPL.
_LANDMARK_JOINTS = {
    11: ("upperarm01.L", "left_shoulder"), 12: ("upperarm01.R", "right_shoulder"),
    13: ("lowerarm01.L", "left_elbow"), 14: ("lowerarm01.R", "right_elbow"),
    15: ("wrist.L", "left_wrist"), 16: ("wrist.R", "right_wrist"),
    23: ("upperleg01.L", "left_hip"), 24: ("upperleg01.R", "right_hip"),
    25: ("lowerleg01.L", "left_knee"), 26: ("lowerleg01.R", "right_knee"),
    27: ("foot.L", "left_ankle"), 28: ("foot.R", "right_ankle"),
}
_LANDMARK_PART = {11: "left shoulder", 12: "right shoulder", 13: "left elbow", 14: "right elbow",
                  15: "left wrist", 16: "right wrist", 23: "left hip", 24: "right hip", 25: "left knee",
                  26: "right knee", 27: "left ankle", 28: "right ankle"}

# ------------------------------------------------------------------------------------------ geometry


def bone_segments(character):
    """(heads B×3, tails B×3, bone index B) of the deform bones: those that carry any skin weight."""
    from ...rigging.character import default_tails

    joints = np.asarray(character.rest_joints, dtype=np.float64)
    tails = character.joint_tails
    if tails is None:
        tails = default_tails(joints, character.parents)
    tails = np.asarray(tails, dtype=np.float64)
    w = np.asarray(character.skin_weights)
    used = np.unique(np.asarray(character.skin_indices)[w > 0])
    return joints[used], tails[used], used


def distance_to_segments(points, heads, tails, chunk=8192):
    """Per point: the distance to the nearest segment and its index.

    |p − a − t·d|² with t = clip((p − a)·d / d·d, 0, 1), expanded so that the point–segment products are matrix
    products (P·Dᵀ, P·Aᵀ): a few BLAS calls for all pairs instead of n×B×3 temporaries."""
    # float32 keeps a 1 cm distance to ~0.3 mm in a 2 m body and halves the memory traffic
    p = np.asarray(points, dtype=np.float32)
    a = np.asarray(heads, dtype=np.float32)
    d = np.asarray(tails, dtype=np.float32) - a
    dd = np.maximum(np.einsum("bc,bc->b", d, d), np.float32(1e-12))
    ad = np.einsum("bc,bc->b", a, d)
    aa = np.einsum("bc,bc->b", a, a)
    best = np.empty(len(p))
    arg = np.empty(len(p), np.int64)
    for s in range(0, len(p), chunk):
        q = p[s:s + chunk]
        pd = q @ d.T - ad                      # (p − a)·d
        t = np.clip(pd / dd, np.float32(0.0), np.float32(1.0))
        dist2 = np.einsum("nc,nc->n", q, q)[:, None] - np.float32(2.0) * (q @ a.T) + aa + t * (t * dd - 2 * pd)
        i = np.argmin(dist2, axis=1)
        arg[s:s + chunk] = i
        best[s:s + chunk] = np.sqrt(np.maximum(dist2[np.arange(len(q)), i].astype(np.float64), 0.0))
    return best, arg


def photo_pose_verts(character):
    """The character posed by its own skin into the photo pose (what un-posing started from)."""
    from ...rigging.unpose import repose

    if character.photo_pose is None:
        return None
    return repose(np.asarray(character.rest_verts, dtype=np.float64), np.asarray(character.skin_indices),
                  np.asarray(character.skin_weights, dtype=np.float64), character.rest_joints, character.parents,
                  character.photo_pose, character.photo_translation)


def photo_pose_transforms(character):
    """World transforms (J×4×4) of the joints in the photo pose (a bone's head is its translation)."""
    from ...rigging.body import skinning

    G, _ = skinning.forward_kinematics(character.photo_pose, character.rest_joints, np.asarray(character.parents),
                                       character.photo_translation)
    return G


def photo_pose_joints(character):
    return None if character.photo_pose is None else photo_pose_transforms(character)[:, :3, 3]


def _pinhole(camera):
    return isinstance(camera, dict) and all(k in camera for k in ("focal_px", "width", "height"))


def _beyond(value, kind, limit):
    return value > limit if kind == "max" else value < limit


def _grade(name, value):
    if value is None or name not in LIMITS:
        return None
    kind, good, usable = LIMITS[name]  # a limit of None: that grade is never left through this check
    sign = 1.0 if kind == "max" else -1.0
    if usable is not None and sign * value > sign * usable:
        return "poor"
    return "usable" if good is not None and sign * value > sign * good else "good"


# ------------------------------------------------------------------------------------------ the check


def _vertex_parts(character, posed, heads, tails, bones, part_of_joint):
    """Each vertex's body part: its dominant bone's, unless in the photo pose (where the photo shows the vertex) it
    lies far nearer another bone, whose part it then takes: the weights may be the very thing that is wrong (a
    limb un-posed with the torso's weights is still named for the limb)."""
    w = np.asarray(character.skin_weights, dtype=np.float64)
    idx = np.asarray(character.skin_indices, dtype=np.int64)
    dominant = idx[np.arange(len(idx)), np.argmax(w, axis=1)]
    if posed is None:
        return part_of_joint[dominant], None
    G = photo_pose_transforms(character)[bones]
    p_heads = G[:, :3, 3]
    p_tails = p_heads + np.einsum("bij,bj->bi", G[:, :3, :3], tails - heads)
    d_near, near = distance_to_segments(posed, p_heads, p_tails)
    slot = np.full(len(part_of_joint), -1)
    slot[bones] = np.arange(len(bones))
    k = slot[dominant]
    a, d = p_heads[k], p_tails[k] - p_heads[k]
    t = np.clip(np.einsum("vc,vc->v", posed - a, d) / np.maximum(np.einsum("vc,vc->v", d, d), 1e-12), 0.0, 1.0)
    d_dom = np.linalg.norm(posed - a - t[:, None] * d, axis=1)
    # far from every bone in the photo too: its weights
    own = (d_dom <= OWN_RATIO * d_near + OWN_SLACK_M) | (d_near > OWN_FAR_M)
    return np.where(own, part_of_joint[dominant], part_of_joint[bones[near]]), d_near


def assess(character, mask=None, landmarks2d=None, visibility=None, fit_numbers=None, estimated=(), photo=None,
           world=None):
    """Measure ``character`` and grade it (see the module docstring).

    ``mask``: the person mask (H×W bool, photo pixels) for the silhouette; ``landmarks2d`` (33×2 photo pixels,
    BlazePose order) and ``visibility`` (33) for the joint residuals; ``fit_numbers``: the reconstruction's
    numbers (``reproj_pct`` is graded); ``estimated``: sentences naming body parts that were outside the photo;
    ``photo``: the photo (H×W×3 float in [0, 1]) for the texture and face checks; ``world``: BlazePose's world
    landmarks (33×3 metres, y down) for the pose checks.
    """
    rest = np.asarray(character.rest_verts, dtype=np.float64)
    faces = np.asarray(character.faces, dtype=np.int64)
    names = list(character.joint_names)
    part_of_joint = np.array([body_part(n) for n in names])
    heads, tails, bones = bone_segments(character)
    posed = photo_pose_verts(character)
    vpart, _ = _vertex_parts(character, posed, heads, tails, bones, part_of_joint)
    numbers, checks, warnings = {}, {}, []

    def record(name, value, sentence=None):
        grade = _grade(name, value)
        limits = LIMITS.get(name, (None, None, None))
        checks[name] = {"value": value, "good": limits[1], "usable": limits[2], "grade": grade}
        numbers[name] = value
        advised = name in ADVISORY and value is not None and _beyond(value, *ADVISORY[name])
        if (grade in ("usable", "poor") or advised) and sentence:
            checks[name]["warning"] = sentence
            warnings.append(sentence)

    # -- rest pose vs the skeleton
    dist, nearest = distance_to_segments(rest, heads, tails)
    far = dist > FAR_M
    far_pct = 100.0 * float(far.mean())
    parts, counts = group_parts(vpart[far])
    record("far_pct", round(far_pct, 3),
           f"Rest pose: {int(far.sum())} vertices ({far_pct:.1f}%) of {parts_phrase(parts)} lie more than "
           f"{FAR_M * 100:.0f} cm from every bone (up to {dist.max():.2f} m): spikes or a garment blown apart.")
    worst = dist > LIMITS["max_bone_distance_m"][1]
    parts_w, _ = group_parts(vpart[worst])
    record("max_bone_distance_m", round(float(dist.max()), 3),
           f"Rest pose: vertices of {parts_phrase(parts_w)} reach {dist.max():.2f} m from the skeleton.")

    # -- edges
    E = unique_edges(faces)
    rest_len = np.linalg.norm(rest[E[:, 0]] - rest[E[:, 1]], axis=1)
    epart = vpart[E[:, 0]]
    p999 = float(np.percentile(rest_len, EDGE_PERCENTILE)) if len(rest_len) else 0.0
    long_ = rest_len > LIMITS["edge_p999_m"][1]
    parts, counts = group_parts(epart[long_])
    record("edge_p999_m", round(p999, 4),
           f"Rest pose: the longest edges ({p999 * 100:.0f} cm at the 99.9th percentile) are on "
           f"{parts_phrase(parts)}: the surface is torn or stretched there.")
    torn = rest_len > LONG_EDGE_M
    pa, pb = vpart[E[torn, 0]], vpart[E[torn, 1]]
    parts, counts = group_parts(np.concatenate([pa, pb]))
    sentence = (f"Rest pose: {int(torn.sum())} edges longer than {LONG_EDGE_M * 100:.0f} cm (up to "
                f"{rest_len.max() * 100:.0f} cm) tear {parts_phrase(parts)} apart.")
    record("long_edges", int(torn.sum()), sentence)
    record("max_edge_m", round(float(rest_len.max()), 3) if len(rest_len) else 0.0,
           None if "warning" in checks["long_edges"] else sentence)

    if posed is not None:
        posed_len = np.linalg.norm(posed[E[:, 0]] - posed[E[:, 1]], axis=1)
        ratio = rest_len / np.maximum(posed_len, 1e-6)
        stretched = (ratio > STRETCH_RATIO) & (rest_len > STRETCH_MIN_M)
        s_pct = 100.0 * float(stretched.mean()) if len(E) else 0.0
        parts, counts = group_parts(np.concatenate([vpart[E[stretched, 0]], vpart[E[stretched, 1]]]))
        record("stretched_pct", round(s_pct, 3),
               f"Rest pose: {int(stretched.sum())} edges of {parts_phrase(parts)} are stretched to over "
               f"{STRETCH_RATIO:.0f}× their length in the photo pose (un-posing pulled them apart).")
        numbers["max_stretch"] = round(float(ratio.max()), 2) if len(ratio) else 1.0
        # spikes: a vertex far out of its one-ring in the rest pose, not in the photo pose
        from ...geometry.mesh import neighbour_mean_operator

        M = neighbour_mean_operator(faces, len(rest))
        out_rest = np.linalg.norm(rest - M @ rest, axis=1)
        out_posed = np.linalg.norm(posed - M @ posed, axis=1)
        # far out of its one-ring in the rest pose and not in the photo pose (un-posing made it), or far out anyway
        spike = ((out_rest > SPIKE_M) & (out_rest > SPIKE_FACTOR * out_posed)) | (out_rest > SPIKE_ANY_M)
        parts, counts = group_parts(vpart[spike])
        height = float(out_rest[spike].max()) if spike.any() else 0.0
        sentence = f"Rest pose: {int(spike.sum())} spikes stick out of {parts_phrase(parts)} (up to {height:.2f} m)."
        record("spikes", int(spike.sum()), sentence)
        record("spike_height_m", round(height, 3), None if "warning" in checks["spikes"] else sentence)

    # -- width against the skeleton
    skel_x = np.concatenate([heads[:, 0], tails[:, 0]])
    skel_w = float(np.ptp(skel_x))
    mesh_w = float(np.ptp(rest[:, 0]))
    ratio_w = mesh_w / max(skel_w, 1e-6)
    margin = 0.5 * (LIMITS["width_ratio"][1] - 1.0) * skel_w
    outside = (rest[:, 0] < skel_x.min() - margin) | (rest[:, 0] > skel_x.max() + margin)
    parts, _ = group_parts(vpart[outside])
    record("width_ratio", round(ratio_w, 3),
           f"Rest pose: the mesh is {ratio_w:.2f}× as wide as its skeleton ({mesh_w:.2f} m); "
           f"{parts_phrase(parts)} stick out sideways.")
    numbers["mesh_width_m"] = round(mesh_w, 3)
    numbers["skeleton_width_m"] = round(skel_w, 3)

    # -- silhouette against the person mask, texture, face and garment: one raster of the photo pose
    camera = character.camera
    height_px = (fit_numbers or {}).get("person_height_px")
    if posed is not None and _pinhole(camera):
        from .seen import PhotoView

        view = PhotoView(posed, faces, vpart[faces[:, 0]], camera, mask=mask, photo=photo,
                         texture=character.texture, loop_uvs=character.loop_uvs,
                         vertex_colors=character.vertex_colors)
        phrase = _phrase
        if view.mask is not None:
            iou, parts = _silhouette(view, vpart)
            record("silhouette_iou", round(iou, 4),
                   f"Silhouette: the character covers the person's outline poorly (IoU {iou:.2f}), most around "
                   f"{parts_phrase(parts)}.")
        for row in (texture_checks(view, phrase, landmarks2d, visibility) + skin_hue_check(view, landmarks2d, visibility)
                    + leg_gap_checks(view, landmarks2d, visibility, height_px)):
            record(*row)
    for row in hip_bulge_check(dist, vpart, _hip_width(character, names)):
        record(*row)
    for row in pose_checks(landmarks2d, visibility, world, fit_numbers, height_px):
        record(*row)

    # -- fit residuals: photo-pose joints against the landmarks
    if landmarks2d is not None and _pinhole(camera) and character.photo_pose is not None:
        res = _landmark_residuals(character, names, np.asarray(landmarks2d, dtype=np.float64), visibility, mask)
        if res is not None:
            mean_pct, per = res
            bad = [p for p, e in per if e > LIMITS["landmark_error_pct"][1]]
            record("landmark_error_pct", round(mean_pct, 3),
                   f"Fit: the character's joints miss the photo's landmarks by {mean_pct:.1f}% of the person's "
                   f"height on average, most at {parts_phrase(bad or [per[0][0]])}.")
            worst_part, worst = per[0]
            record("worst_landmark_pct", round(worst, 3),
                   f"Fit: the character's {worst_part} is {worst:.0f}% of the person's height away from where the "
                   "photo shows it.")
            numbers["landmark_error_by_part"] = {p: round(e, 2) for p, e in per}
    if fit_numbers and fit_numbers.get("reproj_pct") is not None:
        rp = float(fit_numbers["reproj_pct"])
        record("fit_reproj_pct", round(rp, 3),
               f"Fit: the body fits the photo's landmarks loosely (mean error {rp:.1f}% of the person's height).")

    if fit_numbers and fit_numbers.get("seen_fraction") is not None:
        seen = 100.0 * float(fit_numbers["seen_fraction"])
        record("seen_pct", round(seen, 1),
               f"Texture: the photo shows only {seen:.0f}% of the character's surface (a side view, or the body "
               "turned away); the front and back of the body are filled in.")

    # -- verdict: the worst check; parts that were estimated cap it at "usable"
    grades = [c["grade"] for c in checks.values() if c["grade"] is not None]
    verdict = min(grades, key=VERDICTS.index) if grades else "usable"
    estimated = [s for s in (estimated or ()) if s]
    if estimated:
        warnings.append(estimated_sentence(estimated))
        verdict = "usable" if verdict == "good" else verdict
    numbers["estimated_parts"] = estimated
    failed = [n for n, c in checks.items() if c["grade"] == "poor"]
    return {"verdict": verdict, "numbers": numbers, "checks": checks, "warnings": warnings, "poor_checks": failed}


def _hip_width(character, names):
    """Distance between the rest pose's hip joints (the thigh bones' heads), or None."""
    index = {n: i for i, n in enumerate(names)}
    ids = [next((index[c] for c in _LANDMARK_JOINTS[lm] if c in index), None) for lm in (23, 24)]
    if None in ids:
        return None
    j = np.asarray(character.rest_joints, dtype=np.float64)
    return float(np.linalg.norm(j[ids[0]] - j[ids[1]]))


def _phrase(parts):
    return parts_phrase(group_parts(parts)[0])


def _silhouette(view, vpart):
    """IoU of the posed character's raster against the mask, and the parts where they disagree most: each wrong
    pixel takes the part of the nearest projected vertex."""
    from scipy.spatial import cKDTree

    cover, m = view.cover, view.mask
    union = (cover | m).sum()
    iou = float((cover & m).sum() / union) if union else 0.0
    if _grade("silhouette_iou", iou) == "good" or not cover.any():
        return iou, []
    rr, cc = np.nonzero(cover ^ m)
    front = view.depth_ok
    _, nearest = cKDTree(view.uv[front]).query(np.stack([cc + 0.5, rr + 0.5], axis=1))
    parts, _ = group_parts(vpart[front][nearest])
    return iou, parts


def _landmark_residuals(character, names, lm2d, visibility, mask):
    """Mean visibility-weighted error (% of the person's height) and (part, error %) per landmark, worst first."""
    joints = photo_pose_joints(character)
    index = {n: i for i, n in enumerate(names)}
    ids, js = [], []
    for lm, candidates in _LANDMARK_JOINTS.items():
        j = next((index[c] for c in candidates if c in index), None)
        if j is not None:
            ids.append(lm)
            js.append(j)
    if not ids:
        return None
    uv, _ = project(joints[js], character.camera)
    err = np.linalg.norm(uv - lm2d[ids], axis=1)
    if mask is not None and np.asarray(mask).any():
        rows = np.flatnonzero(np.asarray(mask).any(axis=1))
        height = float(rows[-1] + 1 - rows[0])
    else:
        height = float(np.ptp(lm2d[:, 1])) or 1.0
    vis = np.ones(len(ids)) if visibility is None else np.clip(np.asarray(visibility, dtype=np.float64)[ids], 0, 1)
    pct = 100.0 * err / max(height, 1.0)
    mean_pct = float(np.sum(pct * vis) / max(vis.sum(), 1e-9))
    per = sorted(((_LANDMARK_PART[i], float(e)) for i, e, v in zip(ids, pct, vis) if v >= VISIBLE_MIN),
                 key=lambda t: -t[1])
    return mean_pct, per or [(_LANDMARK_PART[ids[0]], float(pct[0]))]

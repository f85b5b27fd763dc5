"""The self-check's checks of what a person sees (inference/checks/{appearance,garment,pose}.py), each on a rendered
fixture photo with known truth: the character coloured the way the render was (its front from the photo, its back
the same colour as its front, as the renderer's outfit is) passes; the same character with the defect a person
sees on real photos (a band of another colour on the back, an orange arm, a grey face, a stage light's tint, a
dress that joins the legs, a coat ballooning in the rest pose, a back view, a crouch, a hand on the face) is
flagged, and the warning names the part."""

import dataclasses

import numpy as np
import pytest

from character_from_photo.inference.builtin import path as builtin_path
from character_from_photo.inference.checks import quality
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import load_photo
from character_from_photo.geometry.camera import project
from character_from_photo.geometry.image import nearest


@pytest.fixture(scope="module")
def built(rendered_photos):
    """name → (character with true colours, person, numbers, photo rgb, truth mask)."""
    out = {}
    for item in rendered_photos:
        if item["name"] not in ("a_pose_average", "walking_slim_skirt"):
            continue
        photo = load_photo(item["photo"])
        person = detect_person(photo)
        rec = builtin_path.reconstruct_builtin(photo, person, {"texture": False})
        ch = builtin_path.character_from_builtin(rec)
        out[item["name"]] = (_true_colours(ch, photo.rgb, item["mask"]), person, rec.numbers, photo.rgb, item)
    return out


def _parts(ch):
    w = np.asarray(ch.skin_weights)
    dom = np.asarray(ch.skin_indices)[np.arange(len(w)), w.argmax(1)]
    return np.array([quality.body_part(ch.joint_names[j]) for j in dom])


def _true_colours(ch, rgb, mask):
    """Vertex colours as the render has them: the photo where a vertex faces the camera inside the true mask, and
    elsewhere the mean of its part's front (the renderer colours each part the same all round)."""
    posed = quality.photo_pose_verts(ch)
    uv, _ = project(posed, ch.camera)
    from character_from_photo.geometry.mesh import vertex_normals

    front = np.einsum("vc,vc->v", vertex_normals(posed, ch.faces), -posed) > 0.3 * np.linalg.norm(posed, axis=1)
    inside = nearest(np.asarray(mask, bool), uv)[0] & nearest(np.ones(mask.shape, bool), uv)[1]
    col = nearest(np.asarray(rgb), uv)[0].astype(np.float64)
    parts = _parts(ch)
    good = front & inside
    for p in np.unique(parts):
        sel = parts == p
        ref = col[sel & good]
        col[sel & ~good] = ref.mean(0) if len(ref) else col[good].mean(0)
    return dataclasses.replace(ch, vertex_colors=col.astype(np.float32), texture=None, loop_uvs=None)


def _assess(ch, person, numbers, rgb, **kw):
    args = dict(mask=person.mask, landmarks2d=person.landmarks2d, visibility=person.visibility, fit_numbers=numbers,
                photo=rgb, world=person.world)
    args.update(kw)
    return quality.assess(ch, **args)


def _grade(q, name):
    """'good' when the check passes; otherwise its grade, or 'flagged' for a check that warns without voting."""
    c = q["checks"][name]
    return c["grade"] if c["grade"] not in (None, "good") else ("flagged" if "warning" in c else "good")


def _back(ch):
    """Vertices facing away from the camera in the photo pose (the filled-in back)."""
    from character_from_photo.geometry.mesh import vertex_normals

    posed = quality.photo_pose_verts(ch)
    return np.einsum("vc,vc->v", vertex_normals(posed, ch.faces), -posed) < 0


def test_true_colours_pass_every_check(built):
    for name, (ch, person, numbers, rgb, _) in built.items():
        q = _assess(ch, person, numbers, rgb)
        for check in ("back_colour_pct", "back_excess_pct", "foreign_colour_pct", "front_colour_de", "face_colour_de",
                      "skin_hue_off_deg", "hip_bulge", "limb_visibility", "facing_deg", "facing_unfaced_deg",
                      "leg_extension", "torso_upright", "hand_face_dist", "legs_split_pct", "legs_joined_pct", "hem_offset_pct"):
            if check in q["checks"]:
                assert _grade(q, check) == "good", (name, check, q["checks"][check])
        assert "back_colour_pct" in q["checks"] and "front_colour_de" in q["checks"] and "facing_deg" in q["checks"]


def test_a_band_of_another_colour_on_the_back(built):
    """A jersey's back band: a green band across the back of the torso, a colour the photo shows nowhere."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    y = np.asarray(ch.rest_verts)[:, 1]
    band = _back(ch) & (_parts(ch) == "torso") & (np.abs(y - np.median(y[_parts(ch) == "torso"])) < 0.12)
    col = np.array(ch.vertex_colors)
    col[band] = (0.1, 0.8, 0.1)
    q = _assess(dataclasses.replace(ch, vertex_colors=col), person, numbers, rgb)
    assert _grade(q, "back_colour_pct") != "good" and "torso" in q["checks"]["back_colour_pct"]["warning"]
    assert _grade(q, "foreign_colour_pct") != "good"


def test_a_band_of_a_trim_colour_on_the_back(built):
    """A jersey's back band in its trim's colour: the colour is on the front, but on a few per cent of it, so the
    palette check passes it and the proportions check flags it, naming the torso."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    parts, back = _parts(ch), _back(ch)
    col = np.array(ch.vertex_colors)
    torso_front = np.flatnonzero((parts == "torso") & ~back)
    far = np.linalg.norm(col[torso_front] - np.median(col[torso_front], axis=0), axis=1)
    trim = col[torso_front[np.argmax(far)]].copy()  # the front's rarest colour, on one vertex of it
    assert (np.linalg.norm(col[torso_front] - trim, axis=1) < 0.1).mean() < 0.05
    y = np.asarray(ch.rest_verts)[:, 1]
    band = back & (parts == "torso") & (np.abs(y - np.median(y[parts == "torso"])) < 0.18)  # most of the back
    col[band] = trim
    q = _assess(dataclasses.replace(ch, vertex_colors=col), person, numbers, rgb)
    assert _grade(q, "back_excess_pct") != "good" and "torso" in q["checks"]["back_excess_pct"]["warning"]
    assert _grade(q, "back_colour_pct") == "good"  # the colour is shown: only its amount gives the band away


def test_an_orange_arm(built):
    """A shadow brightened into an orange arm: the left arm's front is no longer the photo's colour."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    arm = np.isin(_parts(ch), ["left upper arm", "left forearm"])
    col = np.array(ch.vertex_colors)
    col[arm] = np.clip(col[arm] * (1.6, 1.0, 0.4) + (0.25, 0.12, 0.0), 0, 1)
    q = _assess(dataclasses.replace(ch, vertex_colors=col), person, numbers, rgb)
    assert _grade(q, "front_colour_de") != "good", q["checks"]["front_colour_de"]
    assert "left" in q["checks"]["front_colour_de"]["warning"]


def test_a_grey_ghostly_face(built):
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    head = _parts(ch) == "head"
    col = np.array(ch.vertex_colors)
    col[head] = col[head].mean(axis=1, keepdims=True) * 0.55 + (0.0, 0.05, 0.0)
    q = _assess(dataclasses.replace(ch, vertex_colors=col), person, numbers, rgb)
    assert _grade(q, "face_colour_de") != "good" and "darker" in q["checks"]["face_colour_de"]["warning"]


def test_a_stage_light_tint(built):
    """Magenta light on the photo (and so on its texture): the skin's hue is not skin's."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    tinted = np.asarray(rgb) * np.array([1.0, 0.45, 0.95], np.float32)
    q = _assess(ch, person, numbers, tinted)
    assert _grade(q, "skin_hue_off_deg") != "good", q["checks"]["skin_hue_off_deg"]
    assert _grade(_assess(ch, person, numbers, rgb), "skin_hue_off_deg") == "good"


def test_a_dress_in_the_photo_joins_the_legs_the_character_splits(built):
    """The photo's outline joins the legs (a dress to the ankles: the mask filled between the legs' centre lines)
    while the character's legs stand apart."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    lm = person.landmarks2d
    m = np.array(person.mask)
    for r in range(int(max(lm[23, 1], lm[24, 1])), int(min(lm[27, 1], lm[28, 1]))):
        row = np.flatnonzero(m[r])
        if len(row):
            m[r, row.min():row.max() + 1] = True
    q = _assess(ch, person, numbers, rgb, mask=m)
    assert _grade(q, "legs_split_pct") != "good", q["checks"]["legs_split_pct"]
    assert "dress" in q["checks"]["legs_split_pct"]["warning"]


def test_a_skirt_ballooning_in_the_rest_pose(built):
    ch, person, numbers, rgb, _ = built["walking_slim_skirt"]
    parts = _parts(ch)
    rest = np.array(ch.rest_verts, dtype=np.float64)
    sel = np.isin(parts, ["hips", "left thigh", "right thigh"])
    c = np.asarray(ch.rest_joints)[0]
    out = rest[sel] - c
    out[:, 1] = 0.0
    rest[sel] += 0.12 * out / np.linalg.norm(out, axis=1, keepdims=True)
    q = _assess(dataclasses.replace(ch, rest_verts=rest), person, numbers, rgb)
    assert _grade(q, "hip_bulge") != "good", q["checks"]["hip_bulge"]
    assert "check its shape and length" in q["checks"]["hip_bulge"]["warning"]


def test_pose_confidence(built):
    """A back view (the world landmarks turned 180° about the vertical), a crouch (the ankles raised to the knees'
    height and the knees forward), limbs hidden (their visibility low) and a small person are each flagged."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    w = np.array(person.world, dtype=np.float64)
    back = w * (-1.0, 1.0, -1.0)
    q = _assess(ch, person, dict(numbers, face_source="pose"), rgb, world=back)
    assert q["checks"]["facing_unfaced_deg"]["grade"] == "poor" and q["verdict"] == "poor"
    assert "no face was found" in q["checks"]["facing_unfaced_deg"]["warning"]
    # turned 70° with the face found in view: the turn warns (the far side was guessed) and does not reject
    a = np.radians(70.0)
    turn = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    q = _assess(ch, person, dict(numbers, face_source="face mesh"), rgb, world=w @ turn.T)
    assert "facing_unfaced_deg" not in q["checks"] and q["checks"]["facing_deg"]["value"] > 60.0
    assert _grade(q, "facing_deg") == "flagged" and q["verdict"] != "poor", q["warnings"]
    crouch = w.copy()
    for hip, knee, ankle in ((23, 25, 27), (24, 26, 28)):
        thigh = np.linalg.norm(w[knee] - w[hip])
        crouch[knee] = w[hip] + (0.0, 0.25 * thigh, -0.95 * thigh)
        crouch[ankle] = crouch[knee] + (0.0, 0.9 * thigh, 0.3 * thigh)
    q = _assess(ch, person, numbers, rgb, world=crouch)
    assert _grade(q, "leg_extension") != "good", q["checks"]["leg_extension"]
    vis = np.array(person.visibility)
    vis[[13, 15, 25, 27]] = 0.05
    q = _assess(ch, person, numbers, rgb, visibility=vis)
    assert _grade(q, "limb_visibility") != "good" and "left elbow" in q["checks"]["limb_visibility"]["warning"]
    q = _assess(ch, person, dict(numbers, person_height_px=180.0), rgb)
    assert _grade(q, "person_height_px") != "good"


def test_face_checks(built):
    """The face mesh not found, and a hand over the face."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    q = _assess(ch, person, dict(numbers, face_source="pose"), rgb)
    assert _grade(q, "face_found") != "good"
    lm = np.array(person.landmarks2d, dtype=np.float64)
    lm[[15, 17, 19, 21]] = lm[0] + (3.0, 6.0)
    q = _assess(ch, person, numbers, rgb, landmarks2d=lm)
    assert _grade(q, "hand_face_dist") != "good" and "left hand" in q["checks"]["hand_face_dist"]["warning"]


def _leg_line_x(lm, leg, y):
    """x of a leg's hip→knee→ankle polyline (BlazePose ids ``leg``) at row ``y``."""
    for a, b in zip(leg, leg[1:]):
        if min(lm[a, 1], lm[b, 1]) <= y <= max(lm[a, 1], lm[b, 1]):
            return lm[a, 0] + (y - lm[a, 1]) / (lm[b, 1] - lm[a, 1]) * (lm[b, 0] - lm[a, 0])
    return None


def test_trousers_in_the_photo_the_character_joins_the_legs(built):
    """The reverse of a dress made into shorts: the photo's outline shows a gap between the legs from the hips down
    (the middle 40 % between the legs' centre lines carved out of the truth mask) where the character's slim skirt
    joins them; the hem (where the legs part) is then far from the photo's."""
    ch, person, numbers, rgb, _ = built["walking_slim_skirt"]
    lm = np.asarray(person.landmarks2d, dtype=np.float64)
    m = np.array(person.mask)
    for r in range(int(max(lm[23, 1], lm[24, 1])), int(min(lm[27, 1], lm[28, 1]))):
        xs = [_leg_line_x(lm, leg, r + 0.5) for leg in ((23, 25, 27), (24, 26, 28))]
        if None not in xs:
            lo, hi = sorted(xs)
            m[r, int(lo + 0.3 * (hi - lo)):int(np.ceil(hi - 0.3 * (hi - lo)))] = False
    q = _assess(ch, person, numbers, rgb, mask=m)
    assert _grade(q, "legs_joined_pct") != "good", q["checks"]["legs_joined_pct"]
    assert "trousers were made into a skirt" in q["checks"]["legs_joined_pct"]["warning"]
    assert _grade(q, "hem_offset_pct") != "good", q["checks"]["hem_offset_pct"]
    truth = _assess(ch, person, numbers, rgb)
    assert _grade(truth, "legs_joined_pct") == "good" and _grade(truth, "hem_offset_pct") == "good"


def test_a_person_lying_down(built):
    """The world landmarks turned 90° about the left–right axis: the torso lies flat."""
    ch, person, numbers, rgb, _ = built["a_pose_average"]
    w = np.array(person.world, dtype=np.float64)
    lying = np.stack([w[:, 0], -w[:, 2], w[:, 1]], axis=1)
    q = _assess(ch, person, numbers, rgb, world=lying)
    assert _grade(q, "torso_upright") != "good", q["checks"]["torso_upright"]
    assert _grade(_assess(ch, person, numbers, rgb), "torso_upright") == "good"

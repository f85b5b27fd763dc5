"""The self-check (inference/checks/quality.py): good fixture characters pass with no warning; characters broken the ways
real photos break them (spikes, a torn limb, a garment blown apart, a limb un-posed with the wrong bone's weights)
are graded below "good" with a warning that names the broken part; its measurements agree with independent ones."""

import dataclasses
import re

import numpy as np
import pytest

from character_from_photo.inference.builtin import path as builtin_path
from character_from_photo.inference.checks import quality
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import load_photo
from character_from_photo.rigging.body import skinning
from character_from_photo.geometry.mesh import vertex_normals
from character_from_photo.rigging.unpose import character_transforms

from builtin_eval import polygon_silhouette


@pytest.fixture(scope="module")
def built(rendered_photos):
    """name → (character, person, numbers) for every fixture photo (built-in path, no texture: the self-check
    does not look at it)."""
    out = {}
    for item in rendered_photos:
        photo = load_photo(item["photo"])
        person = detect_person(photo)
        rec = builtin_path.reconstruct_builtin(photo, person, {"texture": False})
        out[item["name"]] = (builtin_path.character_from_builtin(rec), person, rec.numbers, item)
    return out


def _assess(ch, person, numbers=None):
    return quality.assess(ch, mask=person.mask, landmarks2d=person.landmarks2d, visibility=person.visibility,
                          fit_numbers=numbers)


def _dominant_part(ch):
    """Each vertex's body part by its dominant weight (the test's own labelling; the self-check uses the nearest
    bone in the photo pose)."""
    w = np.asarray(ch.skin_weights)
    dom = np.asarray(ch.skin_indices)[np.arange(len(w)), w.argmax(1)]
    return np.array([quality.body_part(ch.joint_names[j]) for j in dom])


def _rest_warnings(q):
    return [w for w in q["warnings"] if w.startswith("Rest pose")]


def _warned(q, part, checks=None):
    """Warnings of the failed checks (or the named ones) that mention ``part``."""
    names = checks or [n for n, c in q["checks"].items() if c["grade"] in ("usable", "poor")]
    return [q["checks"][n]["warning"] for n in names if "warning" in q["checks"][n] and part in q["checks"][n]["warning"]]


# ------------------------------------------------------------------------------------------ good characters


def test_good_fixture_characters_raise_no_alarm(built):
    for name, (ch, person, numbers, _) in built.items():
        q = _assess(ch, person, numbers)
        print(name, q["verdict"], {k: v for k, v in q["numbers"].items() if not isinstance(v, (dict, list))})
        assert q["verdict"] == "good", (name, q["warnings"])
        assert q["warnings"] == [], (name, q["warnings"])
        # issue 16's gates hold on the renders of our own body
        assert q["numbers"]["far_pct"] <= 0.5 and q["numbers"]["edge_p999_m"] <= 0.08
        assert q["numbers"]["width_ratio"] <= 1.35


def test_silhouette_iou_matches_an_independent_rasteriser(built):
    """The self-check's IoU (posed by the character's own skin, our raster) against the fixture's polygon
    rasteriser (skimage) on the same posed mesh and its ground-truth mask at full resolution."""
    for name, (ch, person, _, item) in built.items():
        posed = quality.photo_pose_verts(ch)
        H, W = item["mask"].shape
        sil = polygon_silhouette(posed, np.asarray(ch.faces), ch.camera, H, W)
        gt = np.asarray(item["mask"], bool)
        ref = float((sil & gt).sum() / (sil | gt).sum())
        q = quality.assess(ch, mask=gt)
        assert abs(q["numbers"]["silhouette_iou"] - ref) < 0.01, (name, q["numbers"]["silhouette_iou"], ref)


def test_joint_residuals_name_the_landmark_that_is_off(built):
    ch, person, _, item = built["a_pose_average"]
    q = _assess(ch, person)
    assert q["numbers"]["landmark_error_pct"] < 3.0
    lm = np.array(person.landmarks2d, dtype=np.float64)
    lm[25] += (0.0, -0.15 * person.height_px)  # the left knee's landmark 15 % of the height higher
    lm[27] += (0.0, -0.15 * person.height_px)  # and the left ankle's
    q2 = quality.assess(ch, mask=person.mask, landmarks2d=lm, visibility=person.visibility)
    by_part = q2["numbers"]["landmark_error_by_part"]
    assert by_part["left knee"] > 12.0 and by_part["left ankle"] > 12.0 and by_part["right knee"] < 4.0
    assert q2["checks"]["worst_landmark_pct"]["grade"] != "good" and q2["verdict"] != "good"
    assert _warned(q2, "left knee", ["worst_landmark_pct"]) or _warned(q2, "left ankle", ["worst_landmark_pct"])


def test_distance_to_bones_matches_brute_force():
    rng = np.random.default_rng(4)
    heads, tails = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    pts = rng.normal(size=(500, 3)) * 1.5
    got, arg = quality.distance_to_segments(pts, heads, tails, chunk=64)
    t = np.linspace(0.0, 1.0, 20001)
    samples = heads[:, None] + t[None, :, None] * (tails - heads)[:, None]      # 7×T×3
    d = np.linalg.norm(pts[:, None, None] - samples[None], axis=-1).min(axis=2)  # 500×7
    np.testing.assert_allclose(got, d.min(axis=1), atol=2e-4)
    np.testing.assert_array_equal(arg, d.argmin(axis=1))


def test_body_part_names():
    assert quality.body_part("lowerarm02.L") == "left forearm"
    assert quality.body_part("right_knee") == "right lower leg"   # SMPL: the bone that starts at the knee
    assert quality.body_part("upperleg01.R") == "right thigh"
    assert quality.body_part("spine03") == "torso" and quality.body_part("head") == "head"
    assert quality.body_part("finger2-3.L") == "left hand" and quality.body_part("toe1-1.R") == "right foot"


# ------------------------------------------------------------------------------------------ broken characters


def _with_rest(ch, rest):
    return dataclasses.replace(ch, rest_verts=rest)


def test_spikes_on_the_left_forearm(built):
    ch, person, numbers, _ = built["a_pose_average"]
    parts = _dominant_part(ch)
    rng = np.random.default_rng(0)
    idx = rng.choice(np.flatnonzero(parts == "left forearm"), 12, replace=False)
    rest = np.array(ch.rest_verts, dtype=np.float64)
    rest[idx] += vertex_normals(rest, ch.faces)[idx] * rng.uniform(0.4, 1.2, (12, 1))
    q = _assess(_with_rest(ch, rest), person, numbers)
    assert q["verdict"] == "poor", q["warnings"]
    assert _warned(q, "left forearm", ["spikes"]) and _warned(q, "left forearm", ["max_bone_distance_m"])
    assert not any("right" in w for w in _rest_warnings(q)), q["warnings"]


def test_torn_left_lower_leg(built):
    ch, person, numbers, _ = built["a_pose_average"]
    parts = _dominant_part(ch)
    rest = np.array(ch.rest_verts, dtype=np.float64)
    leg = np.isin(parts, ["left lower leg", "left foot"])
    rest[leg] += (0.25, 0.0, 0.0)  # the shin and foot pulled 25 cm off the knee
    q = _assess(_with_rest(ch, rest), person, numbers)
    assert q["verdict"] in ("usable", "poor") and q["checks"]["long_edges"]["grade"] != "good", q["warnings"]
    assert _warned(q, "left lower leg", ["long_edges"]), q["warnings"]
    assert not any("right" in w for w in _rest_warnings(q)), q["warnings"]


def test_exploded_garment_around_the_hips(built):
    """A skirt blown apart: the vertices of the hips and thighs pushed out from the body by 20–60 cm."""
    ch, person, numbers, item = built["walking_slim_skirt"]
    parts = _dominant_part(ch)
    rest = np.array(ch.rest_verts, dtype=np.float64)
    sel = np.flatnonzero(np.isin(parts, ["hips", "left thigh", "right thigh"]))
    rng = np.random.default_rng(1)
    sel = rng.choice(sel, len(sel) // 3, replace=False)
    axis_pt = np.array(ch.rest_joints)[0]
    out = rest[sel] - axis_pt
    out[:, 1] = 0.0
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    rest[sel] += out * rng.uniform(0.2, 0.6, (len(sel), 1))
    q = _assess(_with_rest(ch, rest), person, numbers)
    assert q["verdict"] == "poor", q["warnings"]
    assert q["checks"]["edge_p999_m"]["grade"] == "poor" and q["checks"]["far_pct"]["grade"] != "good"
    for check in ("far_pct", "edge_p999_m", "long_edges"):
        assert any(p in q["checks"][check]["warning"] for p in ("hips", "thigh")), q["checks"][check]["warning"]
        assert not re.search(r"\b(upper arm|forearm|hand|head)\b", q["checks"][check]["warning"])


def test_arm_unposed_with_the_wrong_weights_is_stretched(built):
    """How un-posing breaks on real photos: the photo-pose mesh is right, but a limb's vertices carry another
    bone's weights, so un-posing leaves them where the photo had them. Here the raised left upper arm's vertices
    are skinned to the spine and un-posed with those weights (the inverse of their blended transform)."""
    ch, person, numbers, _ = built["arms_raised_heavy"]
    parts = _dominant_part(ch)
    posed = quality.photo_pose_verts(ch)
    sel = np.flatnonzero(parts == "left upper arm")
    idx, w = np.array(ch.skin_indices), np.array(ch.skin_weights)
    idx[sel] = [ch.joint_names.index("spine02"), 0, 0, 0]
    w[sel] = [1.0, 0.0, 0.0, 0.0]
    A = character_transforms(ch.rest_joints, ch.parents, ch.photo_pose, ch.photo_translation)
    T = skinning.blend_transforms_sparse(A, idx[sel], w[sel].astype(np.float64))
    rest = np.array(ch.rest_verts, dtype=np.float64)
    rest[sel] = np.linalg.solve(T[:, :, :3], (posed[sel] - T[:, :, 3])[..., None])[..., 0]
    broken = dataclasses.replace(ch, rest_verts=rest, skin_indices=idx, skin_weights=w)
    np.testing.assert_allclose(quality.photo_pose_verts(broken), posed, atol=1e-6)  # the photo pose is intact
    q = _assess(broken, person, numbers)
    assert q["verdict"] == "poor", q["warnings"]
    before = _assess(ch, person, numbers)["numbers"]["stretched_pct"]
    assert q["numbers"]["stretched_pct"] > before + 0.1  # edges stretched against the (intact) photo-pose mesh
    assert _warned(q, "left upper arm", ["max_edge_m", "long_edges"]), q["warnings"]
    assert not any("right" in w for w in _rest_warnings(q)), q["warnings"]


def test_estimated_parts_cap_the_verdict(built):
    ch, person, numbers, _ = built["a_pose_average"]
    q = quality.assess(ch, mask=person.mask, estimated=["the legs below the knees"])
    assert q["verdict"] == "usable" and q["numbers"]["estimated_parts"] == ["the legs below the knees"]


def test_whole_frame_mask_is_a_poor_silhouette(built):
    """The black slab of issue 14: a mask that is the whole frame."""
    ch, person, numbers, _ = built["a_pose_average"]
    q = quality.assess(ch, mask=np.ones_like(person.mask))
    assert q["verdict"] == "poor" and q["checks"]["silhouette_iou"]["grade"] == "poor"

"""BVH parsing and retargeting, checked against clips written from one known motion (tests/fixtures/bvh_writer.py).

Oracles: the writer's own rotation matrices (scipy) and forward kinematics for the source, the
specification's rest corrections (tests/fixtures/mocap_oracle.py, scipy only) and
``rigging.skinning.forward_kinematics`` for the character; bone pairs come from the writer's role table and
the per-rig tables in the fixture, not from the retargeting code.
"""

import importlib.util

import numpy as np
import pytest

import bvh_writer as W
import mocap_oracle as O
from character_from_photo.errors import InputError
from character_from_photo.rigging.motion import bone_roles, bvh, retarget, skeleton
from character_from_photo.rigging.body import skinning

TARGET_ROLES = W.TARGET_ROLES

HAS_ANNY = importlib.util.find_spec("anny") is not None
# the MPFB2 reference rigs come from the anny package, an oracle (Python 3.11 tier only)
ORACLE_RIGS = [pytest.param(r, marks=pytest.mark.oracle) for r in ("default", "game_engine")]


@pytest.fixture(scope="module")
def targets():
    out = {"smpl": W.smpl_like_target(), "builtin": W.builtin_target()}
    if HAS_ANNY:
        out["default"] = W.mpfb_target("default")
        out["game_engine"] = W.mpfb_target("game_engine")
    return out


def _rig_roles(rig_name):
    return TARGET_ROLES["default" if rig_name == "builtin" else rig_name]


source_rest = O.clip_rest


def full_rotation_errors(w, res, rig, rig_roles, frame_step=1):
    """({role: per-frame angle errors}, heading) of the character's world rotations against the source's."""
    G, _ = skinning.forward_kinematics(res.rotations, rig.rest_joints, rig.parents, res.root_translation)
    Rw, _ = w.body_world()
    Rw = Rw[::frame_step]
    assert len(Rw) == res.n_frames
    common = [r for r in w.roles if r in rig_roles]
    idx = {r: rig.joint_names.index(n) for r, n in rig_roles.items()}
    C = O.clip_corrections(w, rig, rig_roles)
    D_s = {r: Rw[:, w.names.index(w.roles[r])] for r in common}
    D_t = {r: G[:, idx[r], :3, :3] for r in common}
    for r, lead in O.followers(w.roles, rig_roles).items():
        D_s[r], C[r], D_t[r] = D_s[lead], C[lead], G[:, idx[r], :3, :3]
    return O.rotation_errors(D_s, D_t, C)


# ---------------------------------------------------------------- parser

@pytest.mark.parametrize("conv,orders,six", [
    ("cmu", ("ZXY",), False), ("mixamo", ("XYZ",), True), ("smpl", ("YXZ",), False),
    ("unknown", ("ZXY", "XYZ", "YXZ", "ZYX", "XZY", "YZX"), False),
])
def test_parse_round_trip(conv, orders, six):
    w = W.make_clip(conv, n_frames=12, fps=60, orders=orders, six_channels=six, seed=3)
    clip = bvh.parse_bvh(w.text)
    assert clip.names == w.names
    np.testing.assert_array_equal(clip.parents, w.parents)
    np.testing.assert_allclose(clip.offsets, w.offsets, atol=1e-5)
    np.testing.assert_allclose(clip.rotations, w.rotations, atol=1e-6)
    np.testing.assert_allclose(clip.root_positions, w.root_positions, atol=1e-5)
    assert clip.n_frames == 12 and clip.fps == pytest.approx(60, rel=1e-6)
    for j, e in w.end_sites.items():
        np.testing.assert_allclose(clip.end_sites[j], e, atol=1e-5)
    assert np.isnan(clip.end_sites[[j for j in range(clip.n_joints) if j not in w.end_sites]]).all()
    Rw, Pw = w.world()
    R2, P2 = bvh.forward(clip)
    np.testing.assert_allclose(P2, Pw, atol=1e-4)


def _lines(text):
    return text.splitlines()


def _motion_line(lines, k):
    """1-based line number of frame k's data line."""
    return next(n for n, l in enumerate(lines) if l.startswith("Frame Time")) + 2 + k


@pytest.fixture(scope="module")
def good_text():
    return W.make_clip("cmu", n_frames=6, fps=30).text


def test_truncated_names_the_last_line(good_text):
    lines = _lines(good_text)[:-2]
    with pytest.raises(InputError, match=rf"truncated.*Frames: 6.*4 frame lines.*line {len(lines)}"):
        bvh.parse_bvh("\n".join(lines))
    cut = good_text[: good_text.index("MOTION") - 40]
    with pytest.raises(InputError, match="no MOTION"):
        bvh.parse_bvh(cut)


def test_non_numeric_value_names_its_line(good_text):
    lines = _lines(good_text)
    n = _motion_line(lines, 3)
    vals = lines[n - 1].split()
    vals[7] = "1.2.3"
    lines[n - 1] = " ".join(vals)
    with pytest.raises(InputError, match=rf"line {n}: '1\.2\.3' is not a number"):
        bvh.parse_bvh("\n".join(lines))
    lines = _lines(good_text)
    k = next(i for i, l in enumerate(lines) if "OFFSET" in l and i > 5)
    lines[k] = lines[k].replace("OFFSET", "OFFSET abc", 1)
    with pytest.raises(InputError, match=rf"line {k + 1}: OFFSET of .* must be a number, found 'abc'"):
        bvh.parse_bvh("\n".join(lines))


def test_wrong_channel_count_names_its_line(good_text):
    lines = _lines(good_text)
    n = _motion_line(lines, 2)
    lines[n - 1] = " ".join(lines[n - 1].split()[:-1])
    with pytest.raises(InputError, match=rf"line {n}: expected \d+ channel values .* found \d+"):
        bvh.parse_bvh("\n".join(lines))
    lines = _lines(good_text)
    k = next(i for i, l in enumerate(lines) if "CHANNELS 3" in l)
    lines[k] = lines[k].replace("CHANNELS 3", "CHANNELS 4")
    with pytest.raises(InputError, match=rf"line {k + 2}: joint .* declares 4 channels but"):
        bvh.parse_bvh("\n".join(lines))
    lines = _lines(good_text)
    lines[k] = lines[k].replace("CHANNELS 3", "CHANNELS 9")
    with pytest.raises(InputError, match=rf"line {k + 1}: joint .* invalid channel count 9"):
        bvh.parse_bvh("\n".join(lines))


def test_other_malformed_headers(good_text, tmp_path):
    with pytest.raises(InputError, match="empty"):
        bvh.parse_bvh("")
    bad = good_text.replace("Frame Time: ", "Frame Time: x")
    line = next(n for n, l in enumerate(_lines(bad)) if l.startswith("Frame Time")) + 1
    with pytest.raises(InputError, match=rf"line {line}: 'Frame Time' must be a number"):
        bvh.parse_bvh(bad)
    p = tmp_path / "walk.bvh"
    p.write_text(good_text.replace("{", "", 3))
    with pytest.raises(InputError, match=r"^walk\.bvh: BVH line \d+"):
        bvh.load_bvh(p)
    with pytest.raises(InputError, match="Cannot read"):
        bvh.load_bvh(tmp_path / "missing.bvh")


# ---------------------------------------------------------------- retargeting

NAMINGS = ["cmu", "cmu_max", "biovision", "biovision_nocollar", "mixamo", "mixamo_plain", "smpl", "smplx", "unreal", "unknown",
           "unknown_sided"]
WITH_FINGERS = {"cmu", "cmu_max", "mixamo", "mixamo_plain", "smplx", "unreal"}
POSES = ["T", "A", "I", "anny"]


@pytest.mark.parametrize("up", ["Y", "Z"])
@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("naming", NAMINGS)
def test_full_rotations_onto_the_builtin_rig(targets, naming, pose, up):
    """Every mapped role's full world rotation (twist included) follows the source within 3° median and 8° at
    the 95th percentile after one heading; the fingers are checked where the clip has them."""
    rig = targets["builtin"]
    w = W.make_clip(naming, pose=pose, n_frames=31, fps=60, orders=("ZXY", "YXZ", "XYZ"), seed=7, up=up)
    res = retarget.retarget(bvh.parse_bvh(w.text, source=f"{naming}.bvh"), retarget.Skeleton.from_character(rig),
                            fps=30)
    assert res.source_up == ("+Z" if up == "Z" else "+Y")
    errs, heading = full_rotation_errors(w, res, rig, _rig_roles("builtin"), frame_step=2)
    med, p95 = O.summary(errs)
    assert med < 3.0 and p95 < 8.0, (med, p95, {r: round(float(e.max()), 1) for r, e in errs.items() if e.max() > 8})
    assert abs(heading) < 1.0
    core = ["hips", "chest", "head", "thigh.L", "shin.R", "foot.L", "upper_arm.L", "forearm.R", "hand.L"]
    assert all(r in errs for r in core), sorted(errs)
    fingers = [r for r in errs if r in O.FINGER_ROLES]
    if naming in WITH_FINGERS:
        assert len(fingers) >= 20 if naming not in ("cmu", "cmu_max") else len(fingers) >= 14, sorted(fingers)
    else:
        assert not fingers or naming == "smpl"


@pytest.mark.parametrize("rig_name", ["smpl"] + ORACLE_RIGS)
@pytest.mark.parametrize("naming,pose,facing", [("cmu", "T", 1), ("biovision", "I", 1), ("mixamo", "A", -1),
                                                ("smplx", "T", 1), ("unreal", "A", 1), ("unknown_sided", "T", -1)])
def test_full_rotations_onto_other_rigs(targets, rig_name, naming, pose, facing):
    if rig_name not in targets:
        pytest.skip("the MPFB2 reference rigs need the anny package (oracle tier)")
    rig = targets[rig_name]
    w = W.make_clip(naming, pose=pose, n_frames=25, fps=24, facing=facing, seed=3)
    res = retarget.retarget(bvh.parse_bvh(w.text), retarget.Skeleton.from_character(rig))
    errs, _ = full_rotation_errors(w, res, rig, _rig_roles(rig_name))
    med, p95 = O.summary(errs)
    assert med < 3.0 and p95 < 8.0, (med, p95)
    assert len(errs) >= 17


def test_twist_is_carried(targets):
    """The forearm's motion turns it about its own axis by tens of degrees (which a direction check cannot
    see); the character's forearm and hand follow the full rotation."""
    from scipy.spatial.transform import Rotation

    rig = targets["builtin"]
    w = W.make_clip("mixamo", pose="anny", n_frames=49, fps=24, seed=9)
    Rw, _ = w.body_world()
    rest = source_rest(w)[0]
    axis = rest["hand.L"] - rest["forearm.L"]
    local = np.swapaxes(Rw[:, w.names.index(w.roles["upper_arm.L"])], -1, -2) @ Rw[:, w.names.index(w.roles["forearm.L"])]
    about_axis = np.degrees(np.abs(Rotation.from_matrix(local).as_rotvec() @ (axis / np.linalg.norm(axis))))
    assert about_axis.max() > 20.0
    res = retarget.retarget(bvh.parse_bvh(w.text), retarget.Skeleton.from_character(rig))
    errs, _ = full_rotation_errors(w, res, rig, _rig_roles("builtin"))
    assert np.percentile(errs["forearm.L"], 95) < 3.0 and np.percentile(errs["hand.L"], 95) < 3.0


@pytest.mark.parametrize("units,name", [(W.M, "metres"), (W.CM, "centimetres"), (W.INCH, "inches")])
def test_units_detected_from_leg_length(targets, units, name):
    w = W.make_clip("mixamo_plain", n_frames=5, fps=30, units=units)
    res = retarget.retarget(bvh.parse_bvh(w.text), retarget.Skeleton.from_character(targets["builtin"]))
    assert res.source_units == name
    skel = retarget.Skeleton.from_clip(bvh.parse_bvh(w.text))
    legs = skeleton.leg_length(skel, bone_roles.assign_roles(skel).roles)
    assert legs / units == pytest.approx(0.85, abs=0.1)


def test_z_up_clip_stands_up(targets):
    """The same motion written Z-up and Y-up retargets to the same character motion (the Z-up one is turned,
    not lying down)."""
    rig = targets["builtin"]
    sk = retarget.Skeleton.from_character(rig)
    a = retarget.retarget(bvh.parse_bvh(W.make_clip("cmu", n_frames=9, fps=30, seed=4, up="Y").text), sk)
    b = retarget.retarget(bvh.parse_bvh(W.make_clip("cmu", n_frames=9, fps=30, seed=4, up="Z").text), sk)
    assert (a.source_up, b.source_up) == ("+Y", "+Z")
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-4)
    np.testing.assert_allclose(b.root_translation, a.root_translation, atol=1e-4)


def _leg_length(points):
    return sum(np.linalg.norm(points[k + 1] - points[k]) for k in range(len(points) - 1))


def test_root_trajectory_scaled_by_leg_ratio(targets):
    rig = targets["smpl"]
    w = W.make_clip("cmu", n_frames=61, fps=60, seed=2)
    clip = bvh.parse_bvh(w.text)
    res = retarget.retarget(clip, retarget.Skeleton.from_character(rig), fps=60)
    Rw, Pw = w.world()
    rest_s = {n: w.offsets[j] for j, n in enumerate(w.names)}
    src_leg = np.mean([np.linalg.norm(rest_s[f"{S}Leg"]) + np.linalg.norm(rest_s[f"{S}Foot"]) for S in ("Left", "Right")])
    tj = {n: rig.rest_joints[i] for i, n in enumerate(rig.joint_names)}
    tgt_leg = np.mean([_leg_length([tj[f"{s}_hip"], tj[f"{s}_knee"], tj[f"{s}_ankle"]]) for s in ("left", "right")])
    ratio = tgt_leg / src_leg
    assert res.leg_ratio == pytest.approx(ratio, rel=1e-6)
    G, P = skinning.forward_kinematics(res.rotations, rig.rest_joints, rig.parents, res.root_translation)
    hips_t = P[:, 0]
    hips_s = Pw[:, w.names.index("Hips")]
    np.testing.assert_allclose(hips_t - hips_t[0], ratio * (hips_s - hips_s[0]), atol=1e-6)
    np.testing.assert_allclose(hips_t[0, [0, 2]], rig.rest_joints[0, [0, 2]], atol=1e-9)
    feet_t = P[:, [rig.joint_names.index(n) for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")], 1]
    floor_t = rig.rest_joints[[rig.joint_names.index(n) for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")], 1].min()
    # the floor is matched through the scaled source: the SMPL-like legs and feet differ in proportion, so the
    # character's lowest foot lands near (not exactly on) its own floor
    assert feet_t.min() == pytest.approx(floor_t, abs=0.05 * tgt_leg)


def test_frame_rate_conversion_interpolates(targets):
    """30 fps → 24 fps: the resampled clip follows the writer's motion evaluated at the new frame times."""
    rig = targets["builtin"]
    w30 = W.make_clip("mixamo", n_frames=31, fps=30, seed=5)
    w24 = W.make_clip("mixamo", n_frames=25, fps=24, seed=5)  # same motion, sampled at 24 fps
    np.testing.assert_allclose(w30.rotations[0], w24.rotations[0])
    res = retarget.retarget(bvh.parse_bvh(w30.text), retarget.Skeleton.from_character(rig), fps=24)
    assert res.n_frames == 25 and res.fps == 24
    errs, _ = full_rotation_errors(w24, res, rig, _rig_roles("builtin"))
    med, p95 = O.summary(errs)
    assert med < 1.0 and p95 < 3.0, (med, p95)


def test_warnings_name_only_unmapped_bones_that_move(targets):
    rig = targets["builtin"]
    w = W.make_clip("mixamo", n_frames=20, fps=30, seed=4,
                    extra=[("Prop_Sword", "mixamorig:RightHand"), ("TailBone", "mixamorig:Hips")],
                    drop=["mixamorig:LeftToeBase", "mixamorig:RightToeBase"])
    res = retarget.retarget(bvh.parse_bvh(w.text, source="fight.bvh"), retarget.Skeleton.from_character(rig))
    text = "\n".join(res.warnings)
    assert "fight.bvh" in text and "Prop_Sword" in text and "TailBone" in text
    named = {x.strip().rstrip(".") for m in res.warnings for x in m.rsplit(": ", 1)[-1].split(",")} & set(w.names)
    assert named == {"Prop_Sword", "TailBone"}, named   # not the Mixamo end joints (…4), which do not move
    assert not any(n in text for n in rig.joint_names if len(n) > 4)   # no character bone is named
    # onto a rig without fingers, the finger bones carry motion that is lost: named
    res = retarget.retarget(bvh.parse_bvh(w.text, source="fight.bvh"), retarget.Skeleton.from_character(targets["smpl"]))
    text = "\n".join(res.warnings)
    assert "mixamorig:LeftHandIndex1" in text and "mixamorig:LeftHandIndex4" not in text
    # CMU's hip joints and second neck joint are unmapped but pass their motion on: never named
    w = W.make_clip("cmu", n_frames=10, fps=30, seed=1)
    res = retarget.retarget(bvh.parse_bvh(w.text), retarget.Skeleton.from_character(targets["smpl"]))
    assert not any(n in "\n".join(res.warnings) for n in ("LHipJoint", "Neck1")), res.warnings


def test_unmappable_skeleton_is_an_input_error(targets):
    text = ("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n JOINT b\n {\n"
            "  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\n"
            "MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0 0 0 0\n1 2 3 4 5 6\n")
    clip = bvh.parse_bvh(text, source="snake.bvh")
    with pytest.raises(InputError, match="snake.bvh.*humanoid"):
        retarget.retarget(clip, retarget.Skeleton.from_character(targets["smpl"]))


@pytest.mark.parametrize("naming", NAMINGS)
@pytest.mark.parametrize("pose", ["T", "I", "anny"])
def test_roles_of_every_naming(naming, pose):
    """Named or renamed ('jNN'), the structure finds every role the writer built, 'Shoulder' included."""
    w = W.make_clip(naming, pose=pose, n_frames=3, fps=30)
    skel = retarget.Skeleton.from_clip(bvh.parse_bvh(w.text))
    assert {r: w.names[j] for r, j in retarget.assign_roles(skel).roles.items()} == w.roles
    skel.names = [f"j{i:02d}" for i in range(len(skel.names))]
    roles = retarget.assign_roles(skel)
    assert roles.naming == "unnamed"
    assert {r: w.names[j] for r, j in roles.roles.items()} == w.roles


def test_shoulder_is_settled_by_the_chain():
    """The same word, two roles: 'LeftShoulder' is the clavicle when its child is the upper arm (Mixamo) and
    the upper arm when its child is the elbow (Biovision)."""
    for naming, role in (("mixamo_plain", "clavicle.L"), ("biovision", "upper_arm.L"),
                         ("biovision_nocollar", "upper_arm.L")):
        w = W.make_clip(naming, pose="I", n_frames=2, fps=30)
        skel = retarget.Skeleton.from_clip(bvh.parse_bvh(w.text))
        roles = retarget.assign_roles(skel).roles
        assert skel.names[roles[role]] == "LeftShoulder"


@pytest.mark.parametrize("rig_name", ["smpl", "builtin"] + ORACLE_RIGS)
def test_roles_of_rigs_named_and_renamed(targets, rig_name):
    if rig_name not in targets:
        pytest.skip("the MPFB2 reference rigs need the anny package (oracle tier)")
    rig = targets[rig_name]
    skel = retarget.Skeleton.from_character(rig)
    expected = _rig_roles(rig_name)
    assert {r: rig.joint_names[j] for r, j in retarget.assign_roles(skel).roles.items()} == expected
    skel.names = [f"bone{i:03d}" for i in range(len(skel.names))]
    assert {r: rig.joint_names[j] for r, j in retarget.assign_roles(skel).roles.items()} == expected


def test_mixamo_engine_names(targets):
    rig = targets["builtin"]
    names = bone_roles.engine_names(retarget.Skeleton.from_character(rig))
    assert names["root"] == "mixamorig:Hips" and names["upperarm01.L"] == "mixamorig:LeftArm"
    assert names["finger2-1.R"] == "mixamorig:RightHandIndex1" and names["finger1-3.L"] == "mixamorig:LeftHandThumb3"
    assert names["upperarm02.L"] == "mixamorig:upperarm02.L"
    assert len(set(names.values())) == len(names)


@pytest.mark.parametrize("pose", ["T", "I"])
def test_twist_bones_beside_the_limbs(targets, pose):
    """Unreal-style twist bones (leaves beside the upper arm, forearm, thigh and calf) change no role, and
    their own motion, which nothing on the character holds, is named."""
    twists = [(f"{b}_twist_01_{s}", f"{b}_{s}") for s in "lr" for b in ("upperarm", "lowerarm", "thigh", "calf")]
    w = W.make_clip("unreal", pose=pose, n_frames=8, fps=30, extra=twists)
    skel = retarget.Skeleton.from_clip(bvh.parse_bvh(w.text))
    assert {r: w.names[j] for r, j in retarget.assign_roles(skel).roles.items()} == w.roles
    res = retarget.retarget(bvh.parse_bvh(w.text, source="ue.bvh"), retarget.Skeleton.from_character(targets["builtin"]))
    named = {x.strip().rstrip(".") for m in res.warnings for x in m.rsplit(": ", 1)[-1].split(",")}
    assert named & set(w.names) == {t for t, _ in twists}

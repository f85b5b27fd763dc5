"""Built-in path, body fit (inference/builtin/fit.py, anny_eval.py, raster.py).

Oracles: analytic areas for the rasteriser; a known Anny pose/shape projected through a known camera (exact
landmarks) for the optimiser; the rendered-photo fixture's ground truth (Blender render, Anny's COCO regressor on the
true mesh projected with the true camera) for the fit on real BlazePose output.
"""

import numpy as np
import pytest

from character_from_photo.inference.builtin import fit as body_fit
from character_from_photo.geometry import raster
from character_from_photo.geometry.camera import default_camera, project
from character_from_photo.geometry.rotations import mat_to_aa, rodrigues, swing
from character_from_photo.rigging.body.anny import load_anny


class _Person:
    """A PersonResult-like record (the attributes fit_body reads)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_rasterize_matches_analytic_area_and_depth_order():
    H = W = 200
    # a square of side 100 px made of two triangles, in front of a bigger one at larger depth
    uv = np.array([[50, 50], [150, 50], [150, 150], [50, 150], [0, 0], [200, 0], [0, 200]], float)
    depth = np.array([1, 1, 1, 1, 2, 2, 2], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    fid, bary, z = raster.rasterize(uv, depth, faces, H, W)
    square = np.isin(fid, [0, 1])
    assert square.sum() == 100 * 100                      # pixel centres strictly inside the square
    # the big triangle (pixel centres with x + y <= 200) shows wherever the square does not hide it
    rr, cc = np.mgrid[0:H, 0:W]
    xc, yc = cc + 0.5, rr + 0.5
    in_big = (xc + yc) <= 200
    in_sq = (xc > 50) & (xc < 150) & (yc > 50) & (yc < 150)
    assert np.array_equal(fid == 2, in_big & ~in_sq)
    assert np.allclose(z[square], 1.0) and np.allclose(bary.sum(-1)[fid >= 0], 1.0, atol=1e-5)
    cover = raster.rasterize(uv, depth, faces, H, W, coverage_only=True)
    assert np.array_equal(cover, fid >= 0)


def test_fast_posing_matches_the_body_model():
    """The fit's own posing (sparse blend shapes, level-wise FK, keypoint tables) equals AnnyModel.forward."""
    model = load_anny()
    fm = body_fit.fit_evaluator(model)
    rng = np.random.default_rng(3)
    for _ in range(2):
        shape = rng.uniform(0.05, 0.95, model.n_shape)
        shape[model.phenotype_names.index("age")] = rng.uniform(0.4, 1.0)     # adults (no newborn shapes)
        R = rodrigues(rng.normal(0, 0.3, (model.n_joints, 3)))
        t = rng.normal(0, 1, 3)
        ref = model.forward(shape, R, t)
        verts, joints, _ = fm.posed(shape, R, t)
        assert np.abs(verts - ref.verts).max() < 1e-9 and np.abs(joints - ref.joints).max() < 1e-9
        # the landmark points pushed through skinning equal the regressor applied to the skinned mesh
        X = np.zeros(3 * (1 + len(body_fit.POSE_GROUPS)) + 3 + len(body_fit.FIT_PHENOTYPES))
        prob = body_fit._Problem(fm, np.zeros((33, 2)), np.ones(33), np.zeros((33, 3)), default_camera(100, 100),
                           100.0, shape)
        X[:3] = mat_to_aa(R[0])
        X[prob.n_pose:prob.n_pose + 3] = t
        X[prob.n_pose + 3:] = shape[prob.shape_idx]
        Rx, tx, sx = prob.unpack(X[None])
        posed = model.forward(sx[0], Rx[0], tx[0])
        pts, _ = prob.evaluate(X[None])
        kp = model.keypoints(posed.verts, "all")
        labels = list(model.keypoint_labels)
        for n, i in enumerate(fm.landmarks):
            kind, name = body_fit.LANDMARK_MAP[i]
            want = kp[labels.index(name)] if kind == "kp" else posed.joints[model.joint_names.index(name)]
            assert np.abs(pts[0, n] - want).max() < 1e-9


# BlazePose's 33 landmarks (MediaPipe's pose landmark model card) → what stands for them on the ``anny`` package's
# own body: a label of its COCO keypoint regressor ("kp") or one of its bones' heads ("bone"); written here from
# those two definitions, independently of body_fit.LANDMARK_MAP. Left/right are the person's own sides, as
# in both. Inner/outer eye corners and the mouth corners have no counterpart and stay unused.
BLAZEPOSE_ON_ANNY = {
    0: ("kp", "nose"), 2: ("kp", "left_eye"), 5: ("kp", "right_eye"), 7: ("kp", "left_ear"), 8: ("kp", "right_ear"),
    11: ("kp", "left_shoulder"), 12: ("kp", "right_shoulder"), 13: ("kp", "left_elbow"), 14: ("kp", "right_elbow"),
    15: ("kp", "left_wrist"), 16: ("kp", "right_wrist"),
    17: ("bone", "finger5-1.L"), 18: ("bone", "finger5-1.R"),    # pinky knuckle
    19: ("bone", "finger2-1.L"), 20: ("bone", "finger2-1.R"),    # index knuckle
    21: ("bone", "finger1-2.L"), 22: ("bone", "finger1-2.R"),    # thumb
    23: ("kp", "left_hip"), 24: ("kp", "right_hip"), 25: ("kp", "left_knee"), 26: ("kp", "right_knee"),
    27: ("kp", "left_ankle"), 28: ("kp", "right_ankle"), 29: ("kp", "left_heel"), 30: ("kp", "right_heel"),
    31: ("kp", "left_big_toe"), 32: ("kp", "right_big_toe"),   # "foot index"
}
LOW_TRUST = (0, 2, 5, 7, 8, 17, 18, 19, 20, 21, 22)  # face and hand points: BlazePose reports them less surely


@pytest.fixture(scope="module")
def oracle():
    """The ``anny`` package's own torch model and COCO keypoint regressor (requirements/oracle.txt)."""
    pytest.importorskip("torch")
    anny = pytest.importorskip("anny")
    body = anny.Anny(phenotype_blendshapes="original", skinning_method="lbs", pose_parameterization="local-bone")
    return body, anny.KeypointsRegressor.coco(body)


def _oracle_person(oracle, model, seed):
    """A person posed and shaped by the ``anny`` package itself (local-bone rotations of its own bones), turned
    and placed 3.2 m in front of a known camera; landmarks from its own keypoint regressor and bones through
    BLAZEPOSE_ON_ANNY, the mask filled triangle by triangle by skimage (builtin_eval.polygon_silhouette)."""
    import torch
    from builtin_eval import polygon_silhouette
    from character_from_photo.rigging.body.anny import ANNY_FROM_OURS, PHENOTYPES

    body, regressor = oracle
    rng = np.random.default_rng(seed)
    labels = list(body.bone_labels)
    D = np.tile(np.eye(4), (1, len(labels), 1, 1))
    for n, sd in [("upperarm01.L", 0.4), ("upperarm01.R", 0.4), ("lowerarm01.L", 0.5), ("lowerarm01.R", 0.5),
                  ("upperleg01.L", 0.25), ("upperleg01.R", 0.25), ("lowerleg01.L", 0.3), ("lowerleg01.R", 0.3)]:
        D[0, labels.index(n), :3, :3] = rodrigues(rng.normal(0, sd, 3))
    shape = model.zero_shape()
    with torch.no_grad():
        out = body(pose_parameters=torch.tensor(D),
                   phenotype_kwargs={n: torch.tensor([float(shape[i])], dtype=torch.float64) for i, n in enumerate(PHENOTYPES)})
        kp = regressor(out)[0].numpy()
    yaw = rodrigues(np.array([0.0, rng.uniform(-0.5, 0.5), 0.0]))
    place = lambda p: (p @ ANNY_FROM_OURS) @ yaw.T + np.array([0.0, 0.0, -3.2])  # noqa: E731  anny Z-up → ours
    verts = place(out["vertices"][0].numpy())
    heads = place(out["bone_poses"][0].numpy()[:, :3, 3])
    kp = place(kp)
    pts = np.zeros((33, 3))
    vis = np.zeros(33)
    for i, (kind, name) in BLAZEPOSE_ON_ANNY.items():
        pts[i] = kp[regressor.labels.index(name)] if kind == "kp" else heads[labels.index(name)]
        vis[i] = 0.3 if i in LOW_TRUST else 1.0
    W, H = 768, 1024
    cam = default_camera(W, H)
    uv, _ = project(pts, cam)
    rel = pts - 0.5 * (pts[23] + pts[24])
    world = np.stack([rel[:, 0], -rel[:, 1], -rel[:, 2]], 1)        # BlazePose axes: y down, z away
    mask = polygon_silhouette(verts, model.faces, cam, H, W)
    coco17 = kp[[regressor.labels.index(n) for n in regressor.labels[:17]]]
    return _Person(landmarks2d=uv, visibility=vis, world=world, mask=mask, image_size=(W, H)), verts, coco17, cam


def _fit_errors(model, person, verts, coco17, cam):
    """The fit's COCO-17 keypoints (our regressor on the fitted mesh, projected with the fit's camera) against
    the oracle's own, in % of the person's height; silhouette IoU of the fitted body against the oracle's mask."""
    from builtin_eval import polygon_silhouette

    fit = body_fit.fit_body(person, model)
    hpx = raster.person_height_px(person.mask)
    kp_true, _ = project(coco17, cam)
    kp_fit, _ = project(model.keypoints(fit.verts), fit.camera)
    err = np.linalg.norm(kp_fit - kp_true, axis=1).mean() / hpx
    H, W = person.mask.shape
    iou = raster.iou(polygon_silhouette(fit.verts, fit.faces, fit.camera, H, W), person.mask)
    return fit, err, iou


@pytest.mark.oracle
@pytest.mark.parametrize("seed", [0, 1])
def test_fit_recovers_a_known_pose_from_exact_landmarks(seed, oracle):
    """Targets made by the ``anny`` package (its forward, keypoint regressor and bones) and skimage's rasteriser,
    not by the fit's own landmark map or silhouette; a left/right mix-up in the fit's map shows (next test)."""
    model = load_anny()
    person, verts, coco17, cam = _oracle_person(oracle, model, seed)
    fit, err, iou = _fit_errors(model, person, verts, coco17, cam)
    print(f"seed {seed}: mean COCO-17 error {100 * err:.2f} % of height, silhouette IoU {iou:.3f}, "
          f"reprojection {fit.numbers['reproj_pct']:.2f} %")
    assert err < 0.01 and iou > 0.88
    assert fit.numbers["reproj_pct"] < 1.0
    assert fit.rotmats.shape == (model.n_joints, 3, 3)
    assert np.allclose(fit.rotmats @ np.swapaxes(fit.rotmats, -1, -2), np.eye(3), atol=1e-9)
    assert np.all((fit.shape >= 0) & (fit.shape <= 1))


@pytest.mark.oracle
def test_a_swapped_left_right_landmark_map_is_caught(oracle, monkeypatch):
    """The broken variant: the fit's landmark map with the arms' left and right exchanged."""
    model = load_anny()
    person, verts, coco17, cam = _oracle_person(oracle, model, 0)
    swapped = dict(body_fit.LANDMARK_MAP)
    for a, b in ((11, 12), (13, 14), (15, 16)):
        swapped[a], swapped[b] = body_fit.LANDMARK_MAP[b], body_fit.LANDMARK_MAP[a]
    monkeypatch.setattr(body_fit, "LANDMARK_MAP", swapped)  # the fit's evaluator is cached per map
    fit, err, iou = _fit_errors(model, person, verts, coco17, cam)
    print(f"swapped map: mean COCO-17 error {100 * err:.2f} % of height, silhouette IoU {iou:.3f}")
    assert not (err < 0.01 and iou > 0.88)


def _synthetic_person(model, seed):
    """The robustness test's person (our own forward and the fit's map: it tests the fit's weighting, not
    its targets)."""
    rng = np.random.default_rng(seed)
    shape = model.zero_shape()
    names = list(model.joint_names)
    aa = np.zeros((model.n_joints, 3))
    for n, s in [("upperarm01.L", 0.4), ("upperarm01.R", 0.4), ("lowerarm01.L", 0.5), ("lowerarm01.R", 0.5),
                 ("upperleg01.L", 0.25), ("upperleg01.R", 0.25), ("lowerleg01.L", 0.3), ("lowerleg01.R", 0.3)]:
        aa[names.index(n)] = rng.normal(0, s, 3)
    aa[0] = [0.0, rng.uniform(-0.5, 0.5), 0.0]
    R = rodrigues(aa)
    W, H = 768, 1024
    cam = default_camera(W, H)
    posed = model.forward(shape, R, np.array([0.0, 0.0, -3.2]))
    kp = model.keypoints(posed.verts, "all")
    labels = list(model.keypoint_labels)
    pts = np.zeros((33, 3))
    for i, (kind, name) in body_fit.LANDMARK_MAP.items():
        pts[i] = kp[labels.index(name)] if kind == "kp" else posed.joints[names.index(name)]
    uv, _ = project(pts, cam)
    rel = pts - 0.5 * (pts[23] + pts[24])
    world = np.stack([rel[:, 0], -rel[:, 1], -rel[:, 2]], 1)        # BlazePose axes: y down, z away
    vis = np.ones(33)
    vis[[0, 1, 2, 3, 4, 5, 6, 9, 10]] = 0.3                          # unmapped/low-trust face points
    mask = raster.silhouette(posed.verts, model.faces, cam)
    return _Person(landmarks2d=uv, visibility=vis, world=world, mask=mask, image_size=(W, H)), posed, cam


def test_fit_is_robust_to_invisible_landmarks():
    model = load_anny()
    person, posed, cam = _synthetic_person(model, 2)
    # the right arm's landmarks are hidden and their positions garbage
    hidden = [12, 14, 16, 18, 20, 22]
    rng = np.random.default_rng(5)
    person.landmarks2d = person.landmarks2d.copy()
    person.landmarks2d[hidden] += rng.normal(0, 150, (len(hidden), 2))
    person.visibility = person.visibility.copy()
    person.visibility[hidden] = 0.01
    fit = body_fit.fit_body(person, model)
    kp_true, _ = project(model.keypoints(posed.verts), cam)
    kp_fit, _ = project(model.keypoints(fit.verts), fit.camera)
    hpx = raster.person_height_px(person.mask)
    visible = [0, 1, 2, 3, 4, 5, 7, 9, 11, 12, 13, 14, 15, 16]       # COCO indices away from the right arm
    assert np.linalg.norm(kp_fit - kp_true, axis=1)[visible].mean() < 0.01 * hpx
    assert "right_wrist" in fit.numbers["visibility"]["low"]


# ------------------------------------------------------------------------------------- rendered photos

@pytest.fixture(scope="module")
def fitted(rendered_photos):
    from character_from_photo.inference.photo.person import detect_person

    model = load_anny()
    out = []
    for item in rendered_photos:
        person = detect_person(item["photo"])
        out.append((item, person, body_fit.fit_body(person, model)))
    return out


def test_fit_2d_joint_error_on_rendered_photos(fitted):
    from builtin_eval import polygon_silhouette

    model = load_anny()
    for item, person, fit in fitted:
        kp, _ = project(model.keypoints(fit.verts), fit.camera)
        err = np.linalg.norm(kp - item["coco17"], axis=1).mean() / item["height_px"]
        assert err <= 0.02, f"{item['name']}: mean 2D joint error {100 * err:.2f}% of height"
        assert fit.numbers["reproj_pct"] < 2.0
        # the reported IoU is the one an independent raster of the fitted body gives against the mask it was
        # fitted to, and the bare body covers most of the person's outline (loose clothes are the surface
        # stage's: measured 0.89 tight, 0.79–0.81 skirt and arms raised, 0.66 long dress)
        H, W = person.mask.shape
        iou = raster.iou(polygon_silhouette(fit.verts, fit.faces, fit.camera, H, W), person.mask)
        print(f"{item['name']}: body silhouette IoU {iou:.3f} (reported {fit.numbers['silhouette_iou']:.3f})")
        assert abs(fit.numbers["silhouette_iou"] - iou) < 0.02 and iou > 0.6
        assert fit.numbers["visibility"]["n_visible"] >= 25


def test_fit_numbers_flag_a_poor_fit(fitted):
    """Landmarks that disagree with the mask (a person stage gone wrong) show up in the numbers."""
    model = load_anny()
    item, person, good = fitted[0]
    bad = _Person(landmarks2d=person.landmarks2d.copy(), visibility=person.visibility, world=person.world,
                  mask=np.roll(person.mask, person.mask.shape[1] // 3, axis=1), image_size=person.image_size)
    fit = body_fit.fit_body(bad, model)
    assert fit.numbers["silhouette_iou"] < good.numbers["silhouette_iou"] - 0.3


def test_rotation_helpers():
    rng = np.random.default_rng(0)
    aa = rng.normal(0, 1, (200, 3))
    aa[:5] = aa[:5] / np.linalg.norm(aa[:5], axis=1, keepdims=True) * (np.pi - 1e-4)   # near a half turn
    R = rodrigues(aa)
    assert np.abs(rodrigues(mat_to_aa(R)) - R).max() < 1e-6
    a, b = rng.normal(size=3), rng.normal(size=3)
    S = swing(a, b)
    assert np.allclose(S @ (a / np.linalg.norm(a)), b / np.linalg.norm(b)) and np.isclose(np.linalg.det(S), 1)
    assert np.allclose(swing(a, -a) @ a, -a)

"""Built-in path, step 1: fit the Anny body (global orientation, body pose, phenotype shape) to the person stage.

Input: ``inference.person.detect_person``'s result (33 BlazePose landmarks in photo pixels with visibility, the 33
metric world landmarks in BlazePose's hip-centred, camera-aligned frame, the person mask). Output: a
:class:`BodyFit` with the Anny shape vector, local joint rotations (``rigging.skinning`` convention), root
translation, the photo camera (``camera.py``: the body is placed in the camera frame), the posed body and the fit's
numbers. BlazePose's world landmarks (x right, y down, z away from the camera) map to the camera frame's axes as
(x, -y, -z).

Fit (a small ``scipy.optimize.least_squares`` problem with a batched, hand-vectorised Jacobian):
1. Initial global orientation from the torso frame of the world landmarks, limb swings from their bone
   directions (rest bone → landmark direction, down each chain), the translation from the 2D–3D correspondences
   by linear least squares.
2. Joint refinement of root rotation + translation, 14 joint groups (spine and neck rotations spread over their
   bones) and 2 phenotypes (height, proportions; age stays adult) against: the 2D landmarks through the camera
   (visibility-weighted, robust soft-L1), the metric 3D landmarks relative to the hip centre (25 bone directions,
   which carry depth and the twist from the hand and foot points, plus one overall length ratio for the person's
   size), and priors (rotations towards the rest pose, knees and elbows kept close to hinges, phenotypes towards
   average). Model points are Anny's own COCO keypoint regressor (+ heels and toes) and finger joints for the
   hands, evaluated by ``anny_eval.FastAnny`` (no mesh is skinned inside the optimiser).
   When the 2D error stays above ``RETRY_REPROJ_PCT`` (BlazePose's 3D disagrees with its 2D, typically from behind
   or at steep angles), the problem is solved again with the 3D term weakened and kept if the 2D error drops.
3. Build from the silhouette (``shape_search``): gender, weight and muscle.
After the surface step, ``limb_refine.refine_limbs`` turns the limbs to follow the silhouette-shaped surface.

Numbers (``BodyFit.numbers``): ``reproj_px`` / ``reproj_pct`` (visibility-weighted mean 2D error, % of the person's
height in the mask), ``silhouette_iou`` (body vs mask), ``visibility`` (mean, count ≥ 0.5, names of low ones).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import CancelledError, InputError
from ...geometry.rotations import frame_from, mat_to_aa, rodrigues, swing
from .anny_eval import fast_anny
from ...geometry.camera import default_camera, project, scaled_camera
from ...geometry.image import downscale_mask
from ...geometry.raster import iou, person_height_px, silhouette
from .shape_search import shape_from_silhouette
from .tuning import (BONE_TIP_M, FALLBACK_DEPTH_M, HINGE_WEIGHT, JACOBIAN_STEP, LANDMARK_WEIGHT_FACE,
                     LANDMARK_WEIGHT_FOOT, LANDMARK_WEIGHT_HAND, LENGTH_WEIGHT, MAX_NFEV, MIN_DEPTH_M,
                     PHENOTYPE_MARGIN, POSE_PRIOR, RETRY_3D_FACTOR, RETRY_GAIN, RETRY_MAX_NFEV, RETRY_REPROJ_PCT,
                     SHAPE_PRIOR, SILHOUETTE_SIDE, SOFT_L1_SCALE, VIS_FLOOR, VISIBLE_MIN, WEIGHT_3D)

ADULT_AGE = 0.67  # Anny's "young" adult anchor

# BlazePose landmark → model point.  ("kp", name) = Anny keypoint regressor, ("joint", bone) = bone head.
LANDMARK_MAP = {
    0: ("kp", "nose"), 2: ("kp", "left_eye"), 5: ("kp", "right_eye"), 7: ("kp", "left_ear"), 8: ("kp", "right_ear"),
    11: ("kp", "left_shoulder"), 12: ("kp", "right_shoulder"), 13: ("kp", "left_elbow"), 14: ("kp", "right_elbow"),
    15: ("kp", "left_wrist"), 16: ("kp", "right_wrist"),
    17: ("joint", "finger5-1.L"), 18: ("joint", "finger5-1.R"),
    19: ("joint", "finger2-1.L"), 20: ("joint", "finger2-1.R"),
    21: ("joint", "finger1-2.L"), 22: ("joint", "finger1-2.R"),
    23: ("kp", "left_hip"), 24: ("kp", "right_hip"), 25: ("kp", "left_knee"), 26: ("kp", "right_knee"),
    27: ("kp", "left_ankle"), 28: ("kp", "right_ankle"), 29: ("kp", "left_heel"), 30: ("kp", "right_heel"),
    31: ("kp", "left_big_toe"), 32: ("kp", "right_big_toe"),
}
# relative trust of each landmark in the 2D term (hands and face are less reliable than the big joints)
LANDMARK_WEIGHT = {i: 1.0 for i in LANDMARK_MAP}
LANDMARK_WEIGHT.update({i: LANDMARK_WEIGHT_FACE for i in (0, 2, 5, 7, 8)})
LANDMARK_WEIGHT.update({i: LANDMARK_WEIGHT_HAND for i in range(17, 23)})
LANDMARK_WEIGHT.update({i: LANDMARK_WEIGHT_FOOT for i in range(29, 33)})

# Optimised joints: rotation vectors in world-aligned axes (skinning convention). Spine/neck rotations are
# shared by several bones (each gets the same fraction), so a bend spreads over the chain.
POSE_GROUPS = (
    ("spine", ("spine04", "spine03", "spine02", "spine01")),
    ("neck", ("neck01", "neck02", "neck03", "head")),
    ("upperarm.L", ("upperarm01.L",)), ("lowerarm.L", ("lowerarm01.L",)), ("wrist.L", ("wrist.L",)),
    ("upperarm.R", ("upperarm01.R",)), ("lowerarm.R", ("lowerarm01.R",)), ("wrist.R", ("wrist.R",)),
    ("upperleg.L", ("upperleg01.L",)), ("lowerleg.L", ("lowerleg01.L",)), ("foot.L", ("foot.L",)),
    ("upperleg.R", ("upperleg01.R",)), ("lowerleg.R", ("lowerleg01.R",)), ("foot.R", ("foot.R",)),
)
# Landmarks fit height and proportions only: BlazePose's hip landmarks sit wider than Anny's COCO hips, which drags
# a landmark-fitted gender to "female" for everyone. Gender, weight and muscle come from the silhouette instead.
FIT_PHENOTYPES = ("height", "proportions")

# 3D "bones" between landmarks: (from, to); their vectors (length and direction) are matched.
BONES3D = ((23, 24), (11, 12), (23, 11), (24, 12), (11, 13), (13, 15), (12, 14), (14, 16), (23, 25), (25, 27),
           (24, 26), (26, 28), (27, 31), (29, 31), (28, 32), (30, 32), (15, 19), (15, 17), (16, 20), (16, 18),
           (11, 0), (12, 0), (7, 8), (15, 21), (16, 22))



@dataclass
class BodyFit:
    """The fitted body in the photo (camera frame)."""
    shape: np.ndarray             # (6,) Anny phenotypes (model.phenotype_names order)
    rotmats: np.ndarray           # (J, 3, 3) local rotations (skinning convention)
    translation: np.ndarray       # (3,) root translation (camera frame)
    camera: dict
    verts: np.ndarray             # (V, 3) posed body, camera frame
    joints: np.ndarray            # (J, 3) posed joints
    faces: np.ndarray             # (F, 3)
    model_points: np.ndarray      # (L, 3) fitted model points for the mapped landmarks
    landmark_ids: np.ndarray      # (L,) BlazePose indices of model_points
    numbers: dict = field(default_factory=dict)


def _world_to_ours(world):
    w = np.asarray(world, dtype=np.float64)
    return np.stack([w[:, 0], -w[:, 1], -w[:, 2]], axis=1)


class _Problem:
    def __init__(self, fm, lm2d, vis, world, camera, hpx, shape0):
        self.fm = fm
        self.model = fm.model
        L = fm.landmarks
        self.ids = np.array(L)
        self.lm2d = lm2d[L]
        v = np.clip(vis[L], VIS_FLOOR, 1.0)
        self.w2d = np.sqrt(v * np.array([LANDMARK_WEIGHT[i] for i in L])) / hpx
        self.world = world[L] - 0.5 * (world[23] + world[24])
        pos = {i: n for n, i in enumerate(L)}
        self.bone_a = np.array([pos[a] for a, b in BONES3D])
        self.bone_b = np.array([pos[b] for a, b in BONES3D])
        self.wbone = np.sqrt(np.minimum(v[self.bone_a], v[self.bone_b]))
        self.cam = camera
        names = fm.names
        self.group_joints = [[names.index(n) for n in g[1]] for g in POSE_GROUPS]
        self.n_pose = 3 * (1 + len(POSE_GROUPS))
        self.shape_idx = [self.model.phenotype_names.index(n) for n in FIT_PHENOTYPES]
        self.shape0 = np.array(shape0, dtype=np.float64)
        self.n = self.n_pose + 3 + len(FIT_PHENOTYPES)
        self.hip_l, self.hip_r = pos[23], pos[24]
        J = len(names)
        self.J = J
        # hinge joints (knees, elbows): rotation off the flexion axis is penalised extra
        heads0 = fm.rest(fm.model.blendshape_coefficients(self.shape0[None]))[0][0]
        gnames = [g[0] for g in POSE_GROUPS]
        self.hinge = np.zeros((len(POSE_GROUPS), 3, 3))   # projector off the hinge axis, per group
        for g, gname in enumerate(gnames):
            if gname.startswith("lowerleg"):
                axis = np.array([1.0, 0.0, 0.0])
            elif gname.startswith("lowerarm"):
                side = gname.split(".")[1]
                upper = heads0[names.index(f"lowerarm01.{side}")] - heads0[names.index(f"upperarm01.{side}")]
                axis = np.cross(upper, [0.0, 0.0, 1.0])
                axis /= np.linalg.norm(axis)
            else:
                continue
            self.hinge[g] = np.eye(3) - np.outer(axis, axis)

    def unpack(self, X):
        """X: B×n → rotmats B×J×3×3, trans B×3, shapes B×6."""
        Bn = X.shape[0]
        aa = X[:, :self.n_pose].reshape(Bn, -1, 3)
        R = np.broadcast_to(np.eye(3), (Bn, self.J, 3, 3)).copy()
        R[:, 0] = rodrigues(aa[:, 0])
        for g, joints in enumerate(self.group_joints):
            frac = 1.0 / len(joints)
            Rg = rodrigues(aa[:, g + 1] * frac)
            for j in joints:
                R[:, j] = Rg
        t = X[:, self.n_pose:self.n_pose + 3]
        shapes = np.broadcast_to(self.shape0, (Bn, len(self.shape0))).copy()
        shapes[:, self.shape_idx] = np.clip(X[:, self.n_pose + 3:], 0.0, 1.0)
        return R, t, shapes

    def evaluate(self, X):
        R, t, shapes = self.unpack(X)
        coeff = self.model.blendshape_coefficients(shapes)
        heads, P = self.fm.rest(coeff)
        G = self.fm.fk(R, heads, t)
        return self.fm.points(G, heads, P), X

    def residuals(self, X, weights):
        pts, _ = self.evaluate(X)
        uv, _ = project(pts, self.cam)
        r2d = ((uv - self.lm2d[None]) * self.w2d[None, :, None]).reshape(len(X), -1)
        rel = pts - 0.5 * (pts[:, [self.hip_l]] + pts[:, [self.hip_r]])
        vec_m = rel[:, self.bone_b] - rel[:, self.bone_a]
        vec_w = self.world[self.bone_b] - self.world[self.bone_a]
        len_m = np.linalg.norm(vec_m, axis=-1)
        len_w = np.linalg.norm(vec_w, axis=-1)
        # directions (carry depth and twist), measured as 0.2 m bone tips, and one overall scale (height)
        dirs = vec_m / np.maximum(len_m, 1e-9)[..., None] - (vec_w / np.maximum(len_w, 1e-9)[:, None])[None]
        r3d = (BONE_TIP_M * dirs * self.wbone[None, :, None]).reshape(len(X), -1)
        wl = self.wbone ** 2
        scale = np.log(np.sum(wl * len_m, axis=1) / max(np.sum(wl * len_w), 1e-9))
        r3d = np.concatenate([r3d, LENGTH_WEIGHT * scale[:, None]], axis=1)
        aa = X[:, 3:self.n_pose]
        Bn = len(X)
        g_aa = aa.reshape(Bn, -1, 3)
        off_axis = np.einsum("gab,ngb->nga", self.hinge, g_aa).reshape(Bn, -1)
        rprior = np.concatenate([aa, weights.get("hinge", HINGE_WEIGHT) * off_axis], axis=1)
        sprior = X[:, self.n_pose + 3:] - 0.5
        return np.concatenate([weights["2d"] * r2d, weights["3d"] * r3d,
                               weights["pose"] * rprior, weights["shape"] * sprior], axis=1)


def _initial_pose(prob, world_ours, shape0):
    """Root rotation and limb swings from the world landmarks (a good start for the optimiser)."""
    fm, model = prob.fm, prob.model
    X = np.zeros(prob.n)  # root, groups, translation, phenotypes
    X[prob.n_pose + 3:] = shape0[prob.shape_idx]
    pts0, _ = prob.evaluate(X[None])
    pts0 = pts0[0]
    pos = {i: n for n, i in enumerate(fm.landmarks)}
    w = world_ours

    def torso(P, get):
        hip = get(P, 23) - get(P, 24)
        up = 0.5 * (get(P, 11) + get(P, 12)) - 0.5 * (get(P, 23) + get(P, 24))
        sh = get(P, 11) - get(P, 12)
        return frame_from(hip + sh, up)

    F_model = torso(pts0, lambda P, i: P[pos[i]])
    F_world = torso(w, lambda P, i: P[i])
    R0 = F_world @ F_model.T
    X[:3] = mat_to_aa(R0)
    # limb swings, parent first; each group's rotation is in world-aligned axes composed after the parent
    chains = [("upperarm.L", 11, 13), ("lowerarm.L", 13, 15), ("upperarm.R", 12, 14), ("lowerarm.R", 14, 16),
              ("upperleg.L", 23, 25), ("lowerleg.L", 25, 27), ("upperleg.R", 24, 26), ("lowerleg.R", 26, 28),
              ("foot.L", 27, 31), ("foot.R", 28, 32)]
    gnames = [g[0] for g in POSE_GROUPS]
    for gname, a, b in chains:
        pts, _ = prob.evaluate(X[None])
        pts = pts[0]
        d_model = pts[pos[b]] - pts[pos[a]]
        d_world = w[b] - w[a]
        # the group's joint world rotation G_p: local world-aligned rotation r maps rest dirs; current posed
        # direction = G_p r_old d_rest. New local r = G_p^T S G_p r_old, S = swing(current, target).
        R, t, shapes = prob.unpack(X[None])
        coeff = model.blendshape_coefficients(shapes)
        heads, _ = fm.rest(coeff)
        G = fm.fk(R, heads, t)[0]
        g = gnames.index(gname)
        j = prob.group_joints[g][0]
        Gp = G[fm.parents[j], :3, :3]
        S = swing(d_model, d_world)
        r_new = Gp.T @ S @ Gp @ R[0, j]
        X[3 * (g + 1):3 * (g + 2)] = mat_to_aa(r_new)
    return X


def _solve_translation(prob, X):
    """Root translation putting the model's points on the 2D landmarks (linear least squares in t)."""
    pts, _ = prob.evaluate(X[None])
    p = pts[0] - X[prob.n_pose:prob.n_pose + 3]
    cam = prob.cam
    f, cx, cy = cam["focal_px"], cam["cx"], cam["cy"]
    u, v = prob.lm2d[:, 0], prob.lm2d[:, 1]
    w = prob.w2d
    # u = cx + f (px+tx)/(-(pz+tz))  →  (u-cx)(-(pz+tz)) = f(px+tx)
    A1 = np.stack([f * np.ones_like(u), np.zeros_like(u), (u - cx)], axis=1)
    b1 = -(u - cx) * p[:, 2] - f * p[:, 0]
    A2 = np.stack([np.zeros_like(v), -f * np.ones_like(v), (v - cy)], axis=1)
    b2 = -(v - cy) * p[:, 2] + f * p[:, 1]
    A = np.concatenate([A1 * w[:, None], A2 * w[:, None]])
    b = np.concatenate([b1 * w, b2 * w])
    t, *_ = np.linalg.lstsq(A, b, rcond=None)
    if -(p[:, 2].mean() + t[2]) < MIN_DEPTH_M:  # behind or at the camera: fall back to a safe distance
        t[2] = -(FALLBACK_DEPTH_M + p[:, 2].mean())
    return t


def _jacobian(prob, weights):
    """Forward-difference Jacobian of the residuals, all perturbations evaluated in one batch."""
    def jac(x):
        h = JACOBIAN_STEP
        Xb = np.repeat(x[None], prob.n + 1, axis=0)
        Xb[1:] += np.eye(prob.n) * h
        Xb[1:, prob.n_pose + 3:] = np.where(Xb[1:, prob.n_pose + 3:] > 1.0, x[prob.n_pose + 3:] - h,
                                            Xb[1:, prob.n_pose + 3:])
        r = prob.residuals(Xb, weights)
        step = (Xb[1:] - x[None]).sum(axis=1)
        return ((r[1:] - r[0][None]) / step[:, None]).T
    return jac


def _reproj_pct(prob, X, vis, hpx):
    """Visibility-weighted mean 2D error of the mapped landmarks, % of the person's height."""
    pts, _ = prob.evaluate(X[None])
    uv, _ = project(pts[0], prob.cam)
    err = np.linalg.norm(uv - prob.lm2d, axis=1)
    v = np.clip(vis[prob.fm.landmarks], 0, 1)
    return 100.0 * float(np.sum(err * v) / max(np.sum(v), 1e-9)) / hpx


def fit_body(person, model=None, options=None, progress=None, cancel=None):
    """Fit Anny to a ``PersonResult`` (see module docstring). ``options``: ``focal_px``, ``shape_from_silhouette``
    (default True), ``silhouette_scale`` (resolution of the shape search, default: 256 px on the long side)."""
    from scipy.optimize import least_squares
    from ...rigging.body.anny import load_anny

    options = dict(options or {})
    t0 = time.perf_counter()
    model = model or load_anny()

    def report(frac, stage):
        if cancel is not None and cancel():
            raise CancelledError("Cancelled.")
        if progress is not None:
            progress(frac, stage)

    report(0.0, "Fitting the body")
    W, H = person.image_size
    lm2d = np.asarray(person.landmarks2d, dtype=np.float64)[:, :2]
    vis = np.asarray(person.visibility, dtype=np.float64)
    world = _world_to_ours(person.world)
    mask = np.asarray(person.mask, dtype=bool)
    if lm2d.shape != (33, 2) or world.shape != (33, 3):
        raise InputError("The person stage returned landmarks of an unexpected shape.")
    hpx = person_height_px(mask, lm2d)
    camera = default_camera(W, H, options.get("focal_px"))
    fm = fit_evaluator(model)
    shape0 = model.zero_shape()
    shape0[model.phenotype_names.index("age")] = ADULT_AGE
    prob = _Problem(fm, lm2d, vis, world, camera, hpx, shape0)
    X = _initial_pose(prob, world, shape0)
    X[prob.n_pose:prob.n_pose + 3] = _solve_translation(prob, X)
    report(0.15, "Fitting the body")

    weights = {"2d": 1.0, "3d": float(options.get("weight_3d", WEIGHT_3D)),
               "pose": float(options.get("pose_prior", POSE_PRIOR)),
               "shape": SHAPE_PRIOR, "hinge": float(options.get("hinge", HINGE_WEIGHT))}
    lb = np.full(prob.n, -np.inf)
    ub = np.full(prob.n, np.inf)
    lb[prob.n_pose + 3:] = 0.0
    ub[prob.n_pose + 3:] = 1.0
    X[prob.n_pose + 3:] = np.clip(X[prob.n_pose + 3:], PHENOTYPE_MARGIN, 1 - PHENOTYPE_MARGIN)

    def fun(x):
        return prob.residuals(x[None], weights)[0]

    jac = _jacobian(prob, weights)

    sol = least_squares(fun, X, jac=jac, bounds=(lb, ub), loss="soft_l1", f_scale=SOFT_L1_SCALE, max_nfev=MAX_NFEV,
                        x_scale="jac", tr_solver="lsmr")
    X = sol.x
    nfev = int(sol.nfev)
    # When the metric 3D landmarks disagree with the 2D ones (BlazePose's depth is least reliable from behind or
    # at steep angles), the 2D fit suffers: trust the 3D term less and keep that solution if the 2D error drops.
    err0 = _reproj_pct(prob, X, vis, hpx)
    if err0 > RETRY_REPROJ_PCT and not options.get("weight_3d"):
        weights_lo = dict(weights, **{"3d": weights["3d"] * RETRY_3D_FACTOR})
        sol2 = least_squares(lambda x: prob.residuals(x[None], weights_lo)[0], X, jac=_jacobian(prob, weights_lo),
                             bounds=(lb, ub), loss="soft_l1", f_scale=SOFT_L1_SCALE, max_nfev=RETRY_MAX_NFEV,
                             x_scale="jac",
                             tr_solver="lsmr")
        nfev += int(sol2.nfev)
        if _reproj_pct(prob, sol2.x, vis, hpx) < RETRY_GAIN * err0:
            X = sol2.x
    report(0.6, "Fitting the body")

    R, t, shapes = prob.unpack(X[None])
    rotmats, trans, shape = R[0], t[0], shapes[0]
    faces = model.faces
    sil_scale = float(options.get("silhouette_scale", min(1.0, SILHOUETTE_SIDE / max(W, H))))
    cam_small = scaled_camera(camera, int(round(W * sil_scale)), int(round(H * sil_scale)))
    mask_small = downscale_mask(mask, cam_small["height"], cam_small["width"])
    if options.get("shape_from_silhouette", True) and mask.any():
        shape = shape_from_silhouette(fm, shape, rotmats, trans, mask_small, cam_small, faces)
    report(0.9, "Fitting the body")
    verts, joints, _ = fm.posed(shape, rotmats, trans)
    pts, _ = prob.evaluate(X[None])
    pts = pts[0]
    uv, _ = project(pts, camera)
    err = np.linalg.norm(uv - prob.lm2d, axis=1)
    v = np.clip(vis[fm.landmarks], 0, 1)
    reproj = float(np.sum(err * v) / max(np.sum(v), 1e-9))
    sil = silhouette(verts, faces, cam_small)
    names = [n for n in _landmark_names()]
    low = [names[i] for i in range(33) if vis[i] < VISIBLE_MIN]
    numbers = {
        "reproj_px": reproj,
        "reproj_pct": 100.0 * reproj / hpx,
        "silhouette_iou": iou(sil, mask_small),
        "visibility": {"mean": float(vis.mean()), "n_visible": int((vis >= VISIBLE_MIN).sum()), "low": low},
        "person_height_px": hpx,
        "fit_seconds": time.perf_counter() - t0,
        "optimizer_nfev": nfev,
    }
    report(1.0, "Fitting the body")
    return BodyFit(shape=shape, rotmats=rotmats, translation=trans, camera=camera, verts=verts,
                   joints=joints, faces=np.asarray(faces), model_points=pts,
                   landmark_ids=np.array(fm.landmarks), numbers=numbers)


def _landmark_names():
    from ..photo.blazepose import LANDMARK_NAMES
    return LANDMARK_NAMES


def fit_evaluator(model):
    """The cached fast evaluator of ``model`` for the fit's landmarks."""
    return fast_anny(model, tuple(sorted(LANDMARK_MAP.items())))

"""The learned path: photo + mask → HMR (SMPL θ, β, camera) and PIFu (clothed surface, colours) → the
PIFu mesh aligned to the posed SMPL body → weights transferred, un-posed → a ``Character``.

Frames. Each net sees the crop its own code trains and evaluates on (PIFu: ``pifu.person_box``, 1.138 × the
person's height; SPIN: ``hmr.spin_box``, 1.2 × the larger side of the bounding box); photo pixels link them.
- SPIN's camera frame: x right, y down, z away from the camera; posed SMPL points X map to the HMR crop's
  NDC by the weak-perspective camera: x = s·(X + tx), y = s·(Y + ty).
- The body ("world") frame used for the character: SMPL's own frame with HMR's global orientation
  turned by F = diag(1, −1, −1) (x right, y up, z towards the camera), metres.
- PIFu's normalised space: x right, y up, z towards the camera, [-1, 1]³.
So world → PIFu is a similarity (σ = s × HMR window / PIFu window, R = I, τ from the camera and the two
windows) to begin with. It is refined by a
trimmed, symmetric scale + rigid ICP between the posed body and the PIFu mesh (PIFu's depth is only known
up to its own normalisation, and HMR's camera is approximate). The PIFu mesh is then taken into the world
frame by the inverse similarity, where it stands in the body's pose, and rigged there.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ...errors import CancelledError, InputError
from ...geometry.align import Similarity, similarity_fit
from . import isosurface as surface_mod
from .hmr import HMR, crop_to_crop, hmr_input, smpl_to_pifu, spin_box
from .pifu import PIFu, clips_person, person_box, pifu_input

FLIP = np.diag([1.0, -1.0, -1.0])  # SPIN camera frame ↔ y-up, z-towards-camera frame


def _noop(fraction, stage):
    pass


def _check(cancel):
    if cancel is not None and cancel():
        raise CancelledError()




def refine_alignment(body_pts, mesh_pts, init, iterations=30, trim=2.5, allow_rotation=True, tol=1e-7):
    """Trimmed symmetric ICP for a similarity taking body points (world) onto mesh points (PIFu space).

    Pairs: each body point with its nearest mesh point and each mesh point with its nearest mapped body
    point; pairs farther than ``trim`` × the median pair distance are dropped (loose clothing, hair).
    Returns (Similarity, stats with rms before/after).
    """
    from scipy.spatial import cKDTree

    mesh_tree = cKDTree(mesh_pts)
    sim = init
    rms0 = None
    prev = np.inf
    for it in range(iterations):
        mapped = sim.apply(body_pts)
        d1, i1 = mesh_tree.query(mapped)
        d2, i2 = cKDTree(mapped).query(mesh_pts)
        if rms0 is None:
            rms0 = float(np.sqrt(np.mean(np.concatenate([d1, d2]) ** 2)))
        k1 = d1 <= trim * np.median(d1)
        k2 = d2 <= trim * np.median(d2)
        src = np.concatenate([body_pts[k1], body_pts[i2[k2]]])
        dst = np.concatenate([mesh_pts[i1[k1]], mesh_pts[k2]])
        new = similarity_fit(src, dst)
        if not allow_rotation:
            new = Similarity(new.scale, np.eye(3), np.mean(dst, 0) - new.scale * np.mean(src, 0))
        sim = new
        err = float(np.mean(np.concatenate([d1[k1], d2[k2]]) ** 2))
        if abs(prev - err) < tol * max(err, 1e-12):
            break
        prev = err
    mapped = sim.apply(body_pts)
    d1, _ = mesh_tree.query(mapped)
    d2, _ = cKDTree(mapped).query(mesh_pts)
    rms = float(np.sqrt(np.mean(np.concatenate([d1, d2]) ** 2)))
    return sim, {"icp_iterations": it + 1, "rms_before": rms0, "rms_after": rms}


def initial_alignment(world_verts, camera_verts, camera, hmr_box=None, pifu_box=None):
    """World → PIFu similarity from HMR's weak-perspective camera and the two crop windows (R = I)."""
    p = smpl_to_pifu(camera_verts, camera, hmr_box, pifu_box)
    s = float(camera[0]) * float(crop_to_crop(hmr_box, pifu_box)[0].mean())
    return Similarity(s, np.eye(3), p.mean(0) - s * world_verts.mean(0))


@dataclass
class LearnedResult:
    character: object  # rigging.character.Character
    surface: surface_mod.Surface  # PIFu mesh in PIFu space (with colours)
    world_verts: np.ndarray  # the PIFu mesh in the world frame, in the photo pose
    alignment: Similarity  # world → PIFu space
    hmr: object
    rig: object = None  # rigging.unpose.RigResult (pose offsets δ included)
    stats: dict = field(default_factory=dict)


def reconstruct(photo, models_dir, smpl_model, *, mask=None, resolution=256, start=32, threads=0,
                rest_pose="A", refine=True, name=None, progress=None, cancel=None, paths=None):
    """Run the learned path on ``photo`` (inference.photo.Photo) and return a LearnedResult.

    ``smpl_model``: a rigging.smpl.SMPLModel (the user's SMPL file, loaded). ``mask`` overrides the photo's.
    ``cancel``: a callable returning True to stop (e.g. ``threading.Event().is_set``) → CancelledError.
    ``paths``: optional {model key: file} overriding files of ``models_dir``.
    The character carries vertex colours (no UVs yet: remeshing, UVs and baking are shared stages).
    """
    from ...rigging.character import Character, default_tails
    from ...rigging.unpose import unpose

    report = progress or _noop
    stats = {}
    mask = photo.mask if mask is None else mask
    if mask is None or not np.any(mask):
        raise InputError("The learned path needs a person mask: give the photo an alpha channel or a "
                         "<name>_mask.png, or use the built-in segmentation.")
    paths = paths or {}
    t0 = time.perf_counter()
    report(0.0, "Loading the learned models")
    hmr = HMR(models_dir, threads, paths.get("hmr"))
    pifu = PIFu(models_dir, threads, paths=paths)

    box = person_box(mask)
    hbox = spin_box(mask)
    if clips_person(box, mask):
        stats.setdefault("warnings", []).append(
            "The person is wider than PIFu's square crop (1.138 x their height): PIFu sees them cut at the sides.")
    report(0.02, "Estimating pose and shape (HMR)")
    himg, _ = hmr_input(photo.rgb, mask, hbox)
    pred = hmr.predict(himg)
    _check(cancel)
    report(0.06, "Encoding the photo (PIFu)")
    pimg, _, _ = pifu_input(photo.rgb, mask, box)
    pifu.encode(pimg)
    pifu.release_encoders()
    stats.update(pifu.timings)

    report(0.1, "Reconstructing the clothed surface")
    surf = surface_mod.extract_surface(pifu.occupancy, resolution, start,
                                       progress=lambda f, s: report(0.1 + 0.5 * f, s), cancel=cancel)
    _check(cancel)
    report(0.6, "Colouring the surface")
    t = time.perf_counter()
    surf.colours = pifu.colour(surf.vertices)
    stats["colour_s"] = time.perf_counter() - t
    stats.update({f"surface_{k}": v for k, v in surf.stats.items()})

    report(0.65, "Aligning the body model")
    rotmats_cam = np.asarray(pred.rotmats, np.float64)
    rotmats = rotmats_cam.copy()
    rotmats[0] = FLIP @ rotmats_cam[0]  # the same body, turned upright (y up, facing the camera)
    betas = pred.betas[: smpl_model.n_shape]
    posed_cam = smpl_model.forward(betas, rotmats_cam)
    posed = smpl_model.forward(betas, rotmats)
    sim = initial_alignment(posed.verts, posed_cam.verts, pred.camera, hbox, box)
    if refine:
        sim, icp = refine_alignment(posed.verts, surf.vertices.astype(np.float64), sim)
        stats.update(icp)
    world = sim.inverse(surf.vertices)
    stats["alignment_scale"] = sim.scale

    _check(cancel)
    report(0.7, "Rigging and un-posing")
    rig = unpose(smpl_model, betas, rotmats, None, world, surf.faces, rest_pose=rest_pose,
                 progress=lambda f, s: report(0.7 + 0.3 * f, s))
    character = Character(
        name=name or "Character",
        rest_verts=rig.rest_verts,
        faces=surf.faces.astype(np.int32),
        joint_names=list(smpl_model.joint_names),
        parents=np.asarray(smpl_model.parents),
        rest_joints=rig.rest_joints,
        skin_indices=rig.skin.indices.astype(np.int32),
        skin_weights=rig.skin.weights.astype(np.float32),
        joint_tails=default_tails(rig.rest_joints, smpl_model.parents),
        vertex_colors=surf.colours.astype(np.float32),
        photo_pose=rig.photo_pose,
        photo_translation=rig.photo_translation,
        camera={"kind": "weak_perspective", "s": float(pred.camera[0]), "tx": float(pred.camera[1]),
                "ty": float(pred.camera[2]), "crop_box": [box.cx, box.cy, box.side],
                "hmr_crop_box": [hbox.cx, hbox.cy, hbox.side, hbox.height],
                "world_to_pifu": {"scale": sim.scale, "R": sim.R.tolist(), "t": sim.t.tolist()}},
        metadata={"path": "learned", "body_model": "smpl", "betas": betas.tolist(),
                  "models_dir": models_dir, "resolution": resolution, "stats": stats},
    ).validate()
    stats["total_s"] = time.perf_counter() - t0
    report(1.0, "Done")
    return LearnedResult(character, surf, world, sim, pred, rig, stats)

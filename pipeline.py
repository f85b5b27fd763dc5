"""The whole job, bpy-free: one photo in, one rigged and textured ``Character`` out.

Stages run in order, each timed; ``progress(fraction, stage)`` reports the overall fraction and the
stage's name, and ``cancel()`` (when given) is polled between stages and inside long stages, raising
``CancelledError``. The learned path runs when the user's models are installed and valid (or when it is
forced); otherwise the built-in path. Only ``operators/`` and ``batch.py`` hand the result to Blender.
"""

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

from .errors import CancelledError, CharPhotoError, InputError, ModelError

TEXTURE_SIZES = (1024, 2048, 4096)
REST_POSES = ("A", "T")
PATHS = ("auto", "builtin", "learned")

# Relative cost of each stage, for a progress bar that moves evenly (measured on the built-in path).
STAGE_WEIGHTS = {
    "Reading the photo": 0.02,
    "Finding the person": 0.08,
    "Reconstructing the body": 0.35,  # the learned path rigs inside this stage
    "Rigging": 0.15,
    "Texturing": 0.4,
}


@dataclass
class Options:
    texture_size: int = 2048
    target_faces: int = 40000
    rest_pose: str = "A"            # "A" or "T"
    path: str = "auto"              # "auto", "builtin" or "learned"
    models_dir: str = ""
    smpl_file: str = ""
    threads: int = 0                # 0 = every core

    def builtin(self):
        """The built-in path's options for this job."""
        from .inference.builtin.path import BuiltinOptions

        return BuiltinOptions(rest_pose=self.rest_pose)

    def check(self):
        if self.texture_size not in TEXTURE_SIZES:
            raise InputError(f"Texture size {self.texture_size} is not one of {', '.join(map(str, TEXTURE_SIZES))}.")
        if not 2000 <= self.target_faces <= 500000:
            raise InputError(f"Mesh density {self.target_faces} faces is outside 2,000–500,000.")
        if self.rest_pose not in REST_POSES:
            raise InputError(f"Rest pose '{self.rest_pose}' is not one of A, T.")
        if self.path not in PATHS:
            raise InputError(f"Path '{self.path}' is not one of {', '.join(PATHS)}.")
        return self


@dataclass
class Reconstruction:
    """What either reconstruction path hands to the shared texturing stage and the report."""
    character: object                          # rigging.character.Character, rigged, rest pose, not yet textured
    numbers: dict                              # the path's numbers for report["fit"]
    warnings: list = field(default_factory=list)
    texture_sampler: Optional[Callable] = None        # sampler(positions, normals, face_index) -> (N, 3) sRGB
    texture_sampler_verts: Optional[Callable] = None  # character -> the positions the sampler expects


@dataclass
class Result:
    character: object
    report: dict = field(default_factory=dict)


CANCELLED = "Cancelled by the user; nothing was added."
CANCEL_POLL_S = 0.02  # how often the cancel points below read the flag (a few µs each)


class _CancelPoints:
    """Every function call the job makes on its thread is a cancel point (``sys.setprofile`` on that thread only):
    the core's stages poll ``cancel`` between their steps, but a step (a fit, an unwrap, a bake) can run for
    seconds without one, and ESC must stop the job within 0.5 s. The flag is read at most every CANCEL_POLL_S; a
    set flag raises ``CancelledError`` from the call about to start, as a KeyboardInterrupt would. Only a single
    native call longer than that (one onnxruntime run, one xatlas chart batch) delays it. A profiler already
    running on the thread (a developer's cProfile) is left alone, and so is a job without a cancel flag."""

    def __init__(self, cancel):
        self._cancel = cancel
        self._next = 0.0
        self._active = False

    def _hook(self, frame, event, arg):
        if event in ("call", "c_call"):
            now = time.perf_counter()
            if now >= self._next:
                self._next = now + CANCEL_POLL_S
                if self._cancel():
                    raise CancelledError(CANCELLED)  # Python unsets the hook as it raises; arm() sets it again

    def arm(self):
        if self._cancel is not None and (self._active or sys.getprofile() is None):
            self._active = True
            sys.setprofile(self._hook)

    def disarm(self):
        if self._active:
            sys.setprofile(None)
            self._active = False


class _Stages:
    """Times stages and maps each stage's own 0–1 progress onto the whole job's."""

    def __init__(self, progress, cancel):
        self._progress = progress
        self._cancel = cancel
        self.points = _CancelPoints(cancel)
        self.seconds = {}
        self._done = 0.0
        self._stage = None
        self._t0 = None

    def cancelled(self):
        return self._cancel is not None and bool(self._cancel())

    def check_cancel(self):
        if self._cancel is not None and self._cancel():
            raise CancelledError(CANCELLED)

    def begin(self, stage):
        self.check_cancel()
        self.points.arm()  # again: code that caught an earlier cancel point's error unset it
        self._stage, self._t0 = stage, time.perf_counter()
        self.report(0.0)

    def report(self, fraction, stage=None):
        """Progress callback handed to the core stages (also polls cancel)."""
        self.check_cancel()
        if self._progress is not None:
            w = STAGE_WEIGHTS.get(self._stage, 0.0)
            label = self._stage if stage is None or stage == self._stage else f"{self._stage}: {stage}"
            self._progress(min(1.0, self._done + w * max(0.0, min(1.0, fraction))), label)

    def end(self):
        self.seconds[self._stage] = round(time.perf_counter() - self._t0, 3)
        self._done += STAGE_WEIGHTS.get(self._stage, 0.0)


def learned_models_ready(options):
    """(ready, reason): whether the learned path can run with these options."""
    from .inference.learned.registry import check_models

    if not options.models_dir:
        return False, "no learned models folder is set"
    bad = [s for s in check_models(options.models_dir) if not s.ok]
    if bad:
        # a message names its file already when the file was read; only "not found" needs the name
        return False, "; ".join(s.message if s.message.startswith(s.spec.filename) else f"{s.spec.filename}: {s.message}"
                                for s in bad)
    if not options.smpl_file or not os.path.isfile(options.smpl_file):
        return False, "the SMPL model file is not set or not found"
    return True, ""


def choose_path(options):
    if options.path == "builtin":
        return "builtin", []
    ready, why = learned_models_ready(options)
    if options.path == "learned":
        if not ready:
            raise ModelError(f"The learned path was asked for but cannot run: {why}. "
                             "Set the models folder and SMPL file in the preferences, or use the built-in path.")
        return "learned", []
    return ("learned", []) if ready else ("builtin", [])


# The learned path's camera is SPIN's weak perspective (an orthographic view scaled to the crop). Blender and the
# self-check use pinhole cameras: the same view is a pinhole far away with a long lens. SPIN renders its own
# results that way (5000 px focal length for its 224 px crop: 44.6 crop half-widths), and so does this.
WEAK_PERSPECTIVE_FOCAL = 5000.0 / 112.0


def learned_photo_camera(camera, width, height):
    """A pinhole camera dict (``scene/camera.py``'s convention) that sees the learned character as the photo did,
    from the learned path's record: the refined world → PIFu similarity (PIFu's space is its crop of the photo,
    x right, y up, z towards the camera) and PIFu's crop window (``crop_box``: centre and side in photo pixels).
    The weak-perspective record is kept beside the pinhole keys. None when the record lacks them."""
    import numpy as np

    try:
        cx, cy, side = (float(v) for v in camera["crop_box"][:3])
        sim = camera["world_to_pifu"]
        scale, R, t = float(sim["scale"]), np.asarray(sim["R"], np.float64), np.asarray(sim["t"], np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    if not (scale > 0 and side > 0 and R.shape == (3, 3) and t.shape == (3,) and np.all(np.isfinite(R))
            and np.all(np.isfinite(t))):
        return None
    # pifu = scale·R·X + t; OpenCV camera axes are PIFu's with y and z flipped, moved back by the distance D at
    # which the crop's half side spans WEAK_PERSPECTIVE_FOCAL half sides of focal length
    flip = np.diag([1.0, -1.0, -1.0])
    distance = WEAK_PERSPECTIVE_FOCAL / scale
    out = dict(camera)
    out.update(kind="pinhole_from_weak_perspective", width=int(width), height=int(height),
               focal_px=WEAK_PERSPECTIVE_FOCAL * side / 2.0, cx=cx, cy=cy, R=(flip @ R).tolist(),
               t=(flip @ t / scale + np.array([0.0, 0.0, distance])).tolist())
    return out


def _self_check(character, person, photo, numbers):
    """The finished character measured against the photo (``inference/checks/quality.py``): numbers and a verdict."""
    from .inference.checks.quality import assess

    mask = person.mask if person is not None else photo.mask
    return assess(character, mask=mask,
                  landmarks2d=None if person is None else person.landmarks2d,
                  visibility=None if person is None else person.visibility, fit_numbers=numbers,
                  estimated=() if person is None else person.estimated, photo=photo.rgb,
                  world=None if person is None else person.world)


def skipped_checks(quality, path, person, photo, character):
    """{check: why it did not run} for every self-check that needs what this job did not have."""
    from .inference.checks.quality import LIMITS

    mask = person.mask if person is not None else photo.mask
    camera = character.camera
    pinhole = isinstance(camera, dict) and all(k in camera for k in ("focal_px", "width", "height"))
    no_camera = "the character has no photo camera"
    why = {}
    for name in LIMITS:
        if name in quality["checks"]:
            continue
        if name in ("stretched_pct", "spikes", "spike_height_m"):
            why[name] = "the character has no photo pose to compare the rest pose with"
        elif name == "silhouette_iou":
            why[name] = (no_camera if not pinhole else "there is no person mask" if mask is None
                         else "the character has no photo pose to project")
        elif name in ("landmark_error_pct", "worst_landmark_pct"):
            if not pinhole:
                why[name] = no_camera
            elif person is None:
                why[name] = ("the photo's own mask was used, so the built-in landmark detector did not run "
                             "and there are no landmarks to compare the joints with")
            else:
                why[name] = "none of the photo's landmarks match a joint of this skeleton"
        elif name == "fit_reproj_pct":
            why[name] = ("the learned path fits no landmarks (HMR regresses the pose)" if path == "learned"
                         else "the fit gave no landmark error")
        elif name == "seen_pct":
            why[name] = ("PIFu colours the whole surface, front and back; there is no seen share to measure"
                         if path == "learned" else "the texture stage gave no seen share")
    return why


def run(photo_path, options=None, progress=None, cancel=None):
    """Photo → Result(character, report). Raises CharPhotoError subclasses for anything the user can fix.

    With ``cancel``, the job stops within a fraction of a second once it returns True (``_CancelPoints``), and
    whatever it stops with is reported as the cancel it is (a cancel point inside a model runner would
    otherwise read as that model's failure)."""
    options = (options or Options()).check()
    stages = _Stages(progress, cancel)
    stages.points.arm()
    try:
        return _run(photo_path, options, progress, stages)
    except Exception:
        if stages.cancelled():
            raise CancelledError(CANCELLED) from None
        raise
    finally:
        stages.points.disarm()


def _run(photo_path, options, progress, stages):
    t_start = time.perf_counter()
    warnings = []

    stages.begin("Reading the photo")
    from .inference.photo.load import load_photo
    photo = load_photo(photo_path)
    warnings += photo.warnings
    stages.end()

    path, why = choose_path(options)
    warnings += why
    person = None

    if path == "builtin":
        stages.begin("Finding the person")
        from .inference.photo.person import detect_person
        person = detect_person(photo, progress=stages.report, threads=options.threads or None)
        warnings += list(person.warnings)
        stages.end()

        stages.begin("Reconstructing the body")
        from .inference.builtin import path as builtin_path
        opts = options.builtin()
        rec = builtin_path.reconstruct_builtin(photo, person, opts, progress=stages.report)
        stages.end()

        stages.begin("Rigging")
        recon = Reconstruction(builtin_path.character_from_builtin(rec, opts, progress=stages.report),
                               numbers=rec.numbers, warnings=list(rec.warnings),
                               texture_sampler=rec.texture_sampler, texture_sampler_verts=rec.texture_sampler_verts)
        stages.end()
    else:
        stages.begin("Finding the person")
        if photo.mask is None:  # PIFu needs a mask: the built-in segmentation gives it
            from .inference.photo.person import detect_person
            person = detect_person(photo, progress=stages.report, threads=options.threads or None)
            warnings += list(person.warnings)
            mask = person.mask
        else:
            mask = photo.mask
        stages.end()

        stages.begin("Reconstructing the body")
        from .inference.learned import path as learned_path
        from .rigging.body.smpl import SMPLModel
        smpl = SMPLModel.load(options.smpl_file)
        res = learned_path.reconstruct(photo, options.models_dir, smpl, mask=mask, threads=options.threads,
                                       rest_pose=options.rest_pose, progress=stages.report, cancel=stages.cancelled)
        numbers = dict(res.stats)
        recon = Reconstruction(res.character, numbers=numbers,  # PIFu colours the vertices: no sampler
                               warnings=list(numbers.pop("warnings", [])))
        recon.character.camera = learned_photo_camera(res.character.camera, photo.width, photo.height)
        if recon.character.camera is None:
            recon.warnings.append("The learned models gave no usable camera: the character has no photo camera, "
                                  "and its outline was not checked against the photo.")
        stages.end()

    stages.begin("Texturing")
    from .texturing.character import texture_character
    character = texture_character(recon.character, texture_size=options.texture_size,
                                  target_faces=options.target_faces, sampler=recon.texture_sampler,
                                  sampler_verts=recon.texture_sampler_verts, progress=stages.report)
    stages.end()

    if path == "builtin":  # the face (jaw bone, blinks, visemes) is authored on the built-in body's topology
        from .rigging.face import add_face
        character, face_warnings = add_face(character)
        warnings += face_warnings
    character.validate()
    numbers = dict(recon.numbers)
    warnings += recon.warnings
    stages.begin("Checking the character")
    quality = _self_check(character, person, photo, numbers)
    quality["skipped"] = skipped_checks(quality, path, person, photo, character)
    stages.end()
    warnings += [w for w in quality["warnings"] if w not in warnings]
    # one IoU in the report: the self-check's (the reconstruction's own, at another raster size, is left out)
    numbers.pop("silhouette_iou", None)
    name = os.path.splitext(os.path.basename(photo_path))[0]
    character.name = name
    character.metadata.update({"photo": os.path.abspath(photo_path), "path": path})
    report = {
        "photo": os.path.abspath(photo_path),
        "path": path,
        "seconds": stages.seconds,
        "total_seconds": round(time.perf_counter() - t_start, 3),
        "vertices": int(character.n_verts),
        "faces": int(len(character.faces)),
        "bones": int(character.n_joints),
        "texture_size": int(options.texture_size),
        "silhouette_iou": quality["numbers"].get("silhouette_iou"),
        "fit": numbers,
        "quality": quality,
        "warnings": warnings,
    }
    if progress is not None:
        progress(1.0, "Done")
    return Result(character, report)


__all__ = ["Options", "Reconstruction", "Result", "run", "choose_path", "learned_models_ready", "CharPhotoError"]

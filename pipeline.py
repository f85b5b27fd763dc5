"""The whole job, bpy-free: one photo in, one rigged and textured ``Character`` out.

Stages run in order, each timed; ``progress(fraction, stage)`` reports the overall fraction and the
stage's name, and ``cancel()`` (when given) is polled between stages and inside long stages, raising
``CancelledError``. The learned path runs when the user's models are installed and valid (or when it is
forced); otherwise the built-in path. Only ``operators/`` and ``batch.py`` hand the result to Blender.
"""

import os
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


class _Stages:
    """Times stages and maps each stage's own 0–1 progress onto the whole job's."""

    def __init__(self, progress, cancel):
        self._progress = progress
        self._cancel = cancel
        self.seconds = {}
        self._done = 0.0
        self._stage = None
        self._t0 = None

    def cancelled(self):
        return self._cancel is not None and bool(self._cancel())

    def check_cancel(self):
        if self._cancel is not None and self._cancel():
            raise CancelledError("Cancelled by the user; nothing was added.")

    def begin(self, stage):
        self.check_cancel()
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
        return False, "; ".join(f"{s.spec.filename}: {s.message}" for s in bad)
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


def _self_check(character, person, photo, numbers):
    """The finished character measured against the photo (``inference/checks/quality.py``): numbers and a verdict."""
    from .inference.checks.quality import assess

    mask = person.mask if person is not None else photo.mask
    return assess(character, mask=mask,
                  landmarks2d=None if person is None else person.landmarks2d,
                  visibility=None if person is None else person.visibility, fit_numbers=numbers,
                  estimated=() if person is None else person.estimated)


def run(photo_path, options=None, progress=None, cancel=None):
    """Photo → Result(character, report). Raises CharPhotoError subclasses for anything the user can fix."""
    options = (options or Options()).check()
    stages = _Stages(progress, cancel)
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
        recon = Reconstruction(res.character, numbers=dict(res.stats))  # PIFu colours the vertices: no sampler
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
    stages.end()
    warnings += [w for w in quality["warnings"] if w not in warnings]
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
        "silhouette_iou": numbers.get("silhouette_iou"),
        "fit": numbers,
        "quality": quality,
        "warnings": warnings,
    }
    if progress is not None:
        progress(1.0, "Done")
    return Result(character, report)


__all__ = ["Options", "Reconstruction", "Result", "run", "choose_path", "learned_models_ready", "CharPhotoError"]

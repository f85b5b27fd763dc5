"""The built-in reconstruction path (what every fresh install runs): photo + person stage → Anny fit → clothed
surface shaped to the silhouette → colours from the photo → (optionally) a rigged ``Character``.

Entry points::

    rec = reconstruct_builtin(photo, person, options=None, progress=None)
    char = character_from_builtin(rec, options=None, progress=None)
    char = texturing.texture_character(char, sampler=rec.texture_sampler, sampler_verts=rec.texture_sampler_verts)

``photo``: an ``inference.photo.Photo`` (or a path); ``person``: ``inference.person.detect_person``'s result for it.
``rec`` is a :class:`BuiltinReconstruction`:

- ``verts`` (V×3) / ``faces`` (F×3): the clothed mesh in the photo pose, in the *camera frame* (metres, body-model
  axes: Y up, the camera at the origin looking down -Z; see ``camera.py``). It is exactly aligned with
  ``model.forward(fit.shape, fit.rotmats, fit.translation)`` — the frame the shared weight transfer and
  ``rigging.unpose.unpose`` expect. Same topology as Anny's body mesh (a clean closed manifold).
- ``vertex_colors`` (V×3 sRGB in [0, 1]) and ``sampler(positions, normals, face_index) -> (N, 3)``: a complete
  colour for points on the surface in the same frame as ``verts``. ``texture_sampler`` / ``texture_sampler_verts``
  are the pair ``texturing.texture_character`` takes: the photo's colour with its confidence (N, 4), baked over the
  fill per texel (``builtin_texture.SurfaceTexture.texel_fill``, on the decimated character's own faces), on the
  decimated character re-posed into the photo pose.
- ``fit`` (``body_fit.BodyFit``: shape, rotmats, translation, camera, body verts, joints), ``camera`` (dict:
  ``focal_px``, ``cx``, ``cy``, ``width``, ``height``; projection in ``camera.project``), ``model``.
- ``numbers``: ``reproj_px``, ``reproj_pct`` (mean 2D landmark error, % of the person's height), ``silhouette_iou``
  (the clothed surface vs the person mask, photo camera), ``body_iou`` (the fitted body alone), ``visibility``
  (mean, n_visible, low: landmark names under 0.5), ``seen_fraction`` etc. and timings; ``warnings``: sentences
  for the user when the fit looks poor.

Steps: fit (``body_fit.fit_body``) → surface (``builtin_surface.shape_surface``) → the limbs re-posed so the pose,
not vertex offsets, explains where the surface put them (``limb_refine.refine_limbs``; otherwise un-posing keeps a
limb's photo-space drag as a limb bent off its straight rest bone) → the surface shaped again from that body →
colours. ``fit`` is the refined one (its landmark numbers are the landmark fit's; ``limb_refine_deg`` says how far
each segment turned).

Options: a :class:`BuiltinOptions` (or a dict of its fields, or None for the defaults).
"""

import time
from dataclasses import dataclass, field, fields

import numpy as np

from . import fit as body_fit, surface as builtin_surface, limb_refine
from ...texturing.photo import texture as builtin_texture
from ...rigging.body.parts import vertex_parts
from .garment import build_garment, find_lower_garment, garment_weights, relax_rest
from ...geometry.image import downscale_mask
from ...geometry.raster import iou, silhouette
from .tuning import IOU_SIDE, UNTEXTURED_GREY, WARN_IOU, WARN_REPROJ_PCT, WARN_VISIBLE


@dataclass
class BuiltinOptions:
    """What the built-in path can be told (every field optional)."""
    rest_pose: str = "A"            # "A" or "T", for character_from_builtin
    focal_px: float = None          # None: the default guess from the photo's size
    shape_surface: bool = True      # shape the body to the silhouette (False: the fitted body as it is)
    refine_limbs: bool = True       # re-pose the limbs to follow the shaped surface
    limb_resurface: bool = True     # shape the surface again from the re-posed body
    texture: bool = True            # colour the surface from the photo
    garments: bool = True           # a skirt, dress or long coat found in the photo becomes a surface of its own
    surface: dict = None            # options for builtin_surface.shape_surface
    fit: dict = None                # options for body_fit.fit_body
    model: object = None            # an AnnyModel (default: the shipped one)
    name: str = "Character"

    @classmethod
    def of(cls, options):
        """``options`` as BuiltinOptions: None (defaults), BuiltinOptions, or a dict of its fields (an unknown key
        is a programming error and raises TypeError)."""
        if options is None:
            return cls()
        if isinstance(options, cls):
            return options
        known = {f.name for f in fields(cls)}
        unknown = set(options) - known
        if unknown:
            raise TypeError(f"unknown built-in path option(s): {sorted(unknown)}")
        return cls(**options)


@dataclass
class BuiltinReconstruction:
    verts: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray
    sampler: object
    fit: object
    camera: dict
    model: object
    numbers: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    texture: object = None
    n_body: int = None              # verts[:n_body] are the body's (Anny's topology); the rest the garment's
    garment: object = None          # garment.Garment or None

    @property
    def texture_sampler(self):
        """``sampler(positions, normals, face_index) -> (N, 4)`` for ``texturing.texture_character``: the photo's
        colour and its confidence, baked over the fill per texel (``builtin_texture``)."""
        return None if self.texture is None else self.texture.bake_sampler

    @property
    def texture_sampler_verts(self):
        """For ``texturing.texture_character``: the (decimated) character's vertices posed back into the photo pose,
        i.e. the frame the sampler works in."""
        from ...rigging.unpose import repose

        def posed(ch):
            return repose(ch.rest_verts, ch.skin_indices, np.asarray(ch.skin_weights, dtype=np.float64),
                          ch.rest_joints, ch.parents, ch.photo_pose, ch.photo_translation)
        return posed


RIGID_BONES = ("finger", "metacarpal", "toe", "eye")


def rigid_features(model):
    """Vertices of small features (fingers, toes, eyes) by their dominant bone: moved as blocks by the surface."""
    names = np.array([n.split(".")[0] for n in model.joint_names])
    dominant = names[np.asarray(model.weights).argmax(axis=1)]
    return np.any([np.char.startswith(dominant.astype(str), b) for b in RIGID_BONES], axis=0)


def _stage(progress, lo, hi):
    if progress is None:
        return None
    return lambda f, s: progress(lo + (hi - lo) * float(f), s)


def _photo_rgb(photo):
    from ..photo.load import Photo, load_photo

    if not isinstance(photo, Photo):
        photo = load_photo(photo)
    return photo


def reconstruct_builtin(photo, person, options=None, progress=None):
    """Fit, shape and colour the built-in character for ``photo`` (see the module docstring)."""
    from ...rigging.body.anny import load_anny

    options = BuiltinOptions.of(options)
    t0 = time.perf_counter()
    photo = _photo_rgb(photo)
    model = options.model or load_anny()
    fit_opts = dict(options.fit or {})
    if options.focal_px:
        fit_opts["focal_px"] = options.focal_px
    fit = body_fit.fit_body(person, model, fit_opts, progress=_stage(progress, 0.0, 0.45))
    t_fit = time.perf_counter()
    mask = np.asarray(person.mask, dtype=bool)
    parts = vertex_parts(model)
    garment = None
    if options.shape_surface:
        surf, found = _shape(fit, model, parts, mask, options, _stage(progress, 0.45, 0.8))
        if options.refine_limbs:
            # the pose, not vertex offsets, should explain where the limbs are in the photo (else the rest mesh
            # keeps the offsets: a limb bent away from its straight rest bone)
            fit, _ = limb_refine.refine_limbs(fit, model, surf.verts)
            if options.limb_resurface:
                surf, found = _shape(fit, model, parts, mask, options, None)
        verts, surf_numbers = surf.verts, surf.numbers
        if found is not None:
            garment = build_garment(found, fit.verts, parts, found["camera"])
            surf_numbers.update(garment.numbers)
    else:
        verts, surf_numbers = fit.verts.copy(), {}
    n_body = len(verts)
    faces = np.asarray(fit.faces)
    if garment is not None:
        verts = np.concatenate([verts, garment.verts])
        faces = np.concatenate([faces, garment.faces + n_body])
    t_surf = time.perf_counter()
    tex = None
    colours = np.full((len(verts), 3), UNTEXTURED_GREY)
    sampler = None
    if options.texture:
        tex = builtin_texture.texture_fitted_surface(verts, faces, photo.rgb, person, fit, model, n_body=n_body,
                                                     progress=_stage(progress, 0.8, 1.0))
        colours, sampler = tex.vertex_colors, tex.sampler
    t_tex = time.perf_counter()
    sil = silhouette(verts, faces, fit.camera, scale=min(1.0, IOU_SIDE / max(mask.shape)))
    m_small = downscale_mask(mask, *sil.shape)
    numbers = dict(fit.numbers)
    numbers["body_iou"] = numbers.pop("silhouette_iou")
    numbers["silhouette_iou"] = iou(sil, m_small)
    numbers.update({k: v for k, v in surf_numbers.items() if k.endswith("_m") or k.startswith("garment")})
    if tex is not None:
        numbers.update(tex.numbers)
    numbers.update(fit_seconds=t_fit - t0, surface_seconds=t_surf - t_fit, texture_seconds=t_tex - t_surf,
                   total_seconds=time.perf_counter() - t0)
    warnings = []  # a loose fit and a poor outline are the self-check's to word (inference/quality.py), once
    if numbers["visibility"]["n_visible"] < WARN_VISIBLE:
        warnings.append(f"Only {numbers['visibility']['n_visible']} of 33 body landmarks are clearly visible: "
                        "a full-body photo with the limbs in view works best.")
    return BuiltinReconstruction(verts=verts, faces=faces, vertex_colors=colours, sampler=sampler, fit=fit,
                                 camera=fit.camera, model=model, numbers=numbers, warnings=warnings, texture=tex,
                                 n_body=n_body, garment=garment)


def _shape(fit, model, parts, mask, options, progress):
    """The body surface shaped to the silhouette, each part by its own pixels, and the loose lower garment found in
    the photo (or None), whose pixels the body's legs leave alone."""
    work_side = (options.surface or {}).get("work_side", builtin_surface.WORK_SIDE)
    labels, owner, cam, m, person_px = builtin_surface.part_layout(fit.verts, fit.faces, parts, mask, fit.camera,
                                                                   work_side)
    found = find_lower_garment(fit.verts, fit.joints, model.joint_names, labels, owner, m, cam, person_px) \
        if options.garments else None
    if found is not None:
        owner = np.where(found["owned"], -1, owner)
        found["camera"] = cam
    surf = builtin_surface.shape_surface(fit.verts, fit.faces, mask, fit.camera, options.surface, progress=progress,
                                         rigid=rigid_features(model), parts=parts, owner=owner)
    return surf, found


def character_from_builtin(rec, options=None, progress=None):
    """A rigged ``rigging.character.Character`` in the rest pose (``options.rest_pose``: "A" default, or "T")
    from a :class:`BuiltinReconstruction`: weights transferred from the fitted body, un-posed (``rigging.unpose``),
    vertex colours kept. UVs and the texture are the shared texturing stage's job: ``texturing.texture_character(
    char, sampler=rec.texture_sampler, sampler_verts=rec.texture_sampler_verts)``."""
    from ...rigging.character import Character
    from ...rigging.unpose import unpose
    from ...geometry.proximity import vertex_correspondence
    from ...rigging.weights import concat_skins, transfer_weights

    options = BuiltinOptions.of(options)
    fit, model = rec.fit, rec.model
    # the clothed surface is the fitted body displaced: each vertex keeps its own body vertex's weights (a closest
    # point search would hand a hand touching the chest the chest's weights, and un-posing would tear it off)
    posed = model.forward(fit.shape, fit.rotmats, fit.translation)
    nb = rec.n_body if rec.n_body is not None else len(rec.verts)
    body_faces = np.asarray(rec.faces)[:len(model.faces)]
    skin = transfer_weights(posed.verts, model.faces, model.weights, model.parents, rec.verts[:nb], body_faces,
                            correspondence=vertex_correspondence(posed.verts, model.faces, rec.verts[:nb]))
    if rec.garment is not None:
        skin = concat_skins(skin, garment_skin(rec.garment, posed, model))
    rig = unpose(model, fit.shape, fit.rotmats, fit.translation, rec.verts, rec.faces, skin=skin,
                 rest_pose=options.rest_pose, progress=_stage(progress, 0.0, 1.0))
    if rec.garment is not None:
        rig.rest_verts[nb:] = relax_rest(rig.rest_verts[nb:], rig.rest_joints, model.joint_names)
    name = options.name
    meta = {"path": "builtin", "body_model": "anny",
            "shape": {n: float(v) for n, v in zip(model.phenotype_names, fit.shape)},
            "fit_numbers": {k: v for k, v in rec.numbers.items() if isinstance(v, (int, float, str))}}
    camera = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in rec.camera.items()}
    return Character(name=name, rest_verts=rig.rest_verts, faces=np.asarray(rec.faces, dtype=np.int32),
                     joint_names=list(model.joint_names), parents=np.asarray(model.parents),
                     rest_joints=rig.rest_joints, skin_indices=rig.skin.indices.astype(np.int32),
                     skin_weights=rig.skin.weights.astype(np.float32),
                     vertex_colors=np.asarray(rec.vertex_colors, dtype=np.float32),
                     photo_pose=rig.photo_pose, photo_translation=rig.photo_translation,
                     camera=camera, metadata=meta)


def garment_skin(garment, posed, model):
    """SkinWeights of the garment's vertices (``garment.garment_weights``), with their closest body points."""
    from ...geometry.proximity import closest_points
    from ...rigging.weights import SkinWeights, prune

    idx, w = prune(garment_weights(garment, posed.joints, model.joint_names))
    corr = closest_points(posed.verts, model.faces, garment.verts)
    return SkinWeights(idx, w, corr, np.ones(len(garment.verts)))

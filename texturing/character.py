"""The shared texturing stage on a rigged ``Character``: decimate (attributes carried over), unwrap with xatlas,
bake the texture (from a per-texel sampler or the vertex colours). See the package docstring for the conventions."""

from dataclasses import replace

from ..errors import InputError
from . import bake, decimate, uv_atlas
from .tuning import DEFAULT_TARGET_FACES, GUTTER_PX


def texture_character(character, texture_size=2048, target_faces=DEFAULT_TARGET_FACES, sampler=None, sampler_verts=None,
                      gutter_px=GUTTER_PX, progress=None):
    """Decimate, unwrap and bake a ``rigging.character.Character``; returns a new record with ``loop_uvs``
    (F, 3, 2) and ``texture`` (H, W, 4) uint8 sRGB, row 0 = top.

    Colours come from ``sampler(positions, normals, face_index) -> (N, 3|4) sRGB`` when given (positions on
    ``sampler_verts(decimated_character)`` if that is given, e.g. the mesh posed as in the photo, else on the
    rest mesh; a fourth channel is the sampled colour's weight over the decimated character's vertex colours,
    which decimation carried over from the closest point in the rest pose — or, for a sampler with an
    ``under(character, decimated)`` method, over the per-texel colours ``under(face_index, bary) -> (N, 3)`` it
    returns, e.g. a fill whose steps stay sharp between vertices), otherwise from the character's
    ``vertex_colors``. Vertex colours are kept on the record.
    """
    def sub(lo, hi):
        if progress is None:
            return None
        return lambda f, stage: progress(lo + (hi - lo) * f, stage)

    if sampler is None and character.vertex_colors is None:
        raise InputError("There is nothing to bake: the character has no vertex colours and no sampler.")
    ch = decimate.decimate_character(character, target_faces, progress=sub(0.0, 0.15))
    atlas = uv_atlas.build_atlas(ch.rest_verts, ch.faces, texture_size=texture_size, gutter_px=gutter_px,
                                 progress=sub(0.15, 0.5))
    if sampler is not None:
        verts = ch.rest_verts if sampler_verts is None else sampler_verts(ch)
        res = bake.bake_sampler(atlas.loop_uvs, ch.faces, verts, sampler, size=texture_size,
                                progress=sub(0.5, 1.0), under=_under(sampler, character, ch))
    else:
        res = bake.bake_vertex_colors(atlas.loop_uvs, ch.faces, ch.vertex_colors, size=texture_size,
                                      progress=sub(0.5, 1.0))
    meta = dict(ch.metadata)
    meta["texture"] = {"size": int(texture_size), "charts": atlas.chart_count,
                       "coverage": float(res.coverage.mean()), "gutter_px": gutter_px,
                       "chart_separation_px": float(atlas.chart_separation_px)}
    return replace(ch, loop_uvs=atlas.loop_uvs, texture=res.image, metadata=meta)


def _under(sampler, character, decimated):
    """What the bake puts under the sampler's colours: the sampler's own per-texel colours where it offers them
    (``under``), else the decimated character's vertex colours."""
    own = getattr(sampler, "under", None)
    texels = own(character, decimated) if own is not None else None
    return decimated.vertex_colors if texels is None else texels

"""Texturing (bpy-free): decimation with attribute transfer, xatlas UV atlas, texture baking.

The usual order, on plain arrays (or on a ``rigging.character.Character`` via ``decimate_character``):

1. ``decimate.decimate(verts, faces, target_faces=40000, skin_indices=..., skin_weights=..., vertex_colors=...)``
   — quadric decimation (fast-simplification) that keeps the silhouette; skin weights and vertex colours are
   carried to the new vertices from the closest point on the original surface.
2. ``uv_atlas.build_atlas(verts, faces, texture_size=2048)`` — xatlas charts tuned for speed, packed so charts
   are at least two gutters apart at ``texture_size``; returns per-corner UVs (F, 3, 2) on the *original*
   vertex indexing (Blender stores UVs per loop, so the mesh topology and skin weights stay untouched).
3. ``bake.bake_vertex_colors(...)`` or ``bake.bake_sampler(...)`` — rasterise the UV triangles, interpolate,
   fill the gutter from the nearest chart; returns an (H, W, 4) uint8 sRGB image, row 0 = top (v = 1).

Conventions (shared with ``scene/material.py``):
- UV origin bottom-left (u right, v up), as Blender and glTF store UVs; image row 0 is the *top* of the
  image (v = 1), as PNG files and PIL store it. Blender's ``Image.pixels`` start at the bottom row, so the
  Blender layer flips rows when it copies the array in.
- Colours are sRGB-encoded in [0, 1] (vertex colours) or bytes (texture). Interpolation across a triangle
  happens in *linear* light, as Cycles does when it bakes a colour attribute into an sRGB image.
"""


def texture_character(character, texture_size=2048, target_faces=40000, sampler=None, sampler_verts=None,
                      gutter_px=4, progress=None):
    """Decimate, unwrap and bake a ``rigging.character.Character``; returns a new record with ``loop_uvs``
    (F, 3, 2) and ``texture`` (H, W, 4) uint8 sRGB, row 0 = top.

    Colours come from ``sampler(positions, normals, face_index) -> (N, 3|4) sRGB`` when given (positions on
    ``sampler_verts(decimated_character)`` if that is given, e.g. the mesh posed as in the photo, else on the
    rest mesh), otherwise from the character's ``vertex_colors``. Vertex colours are kept on the record.
    """
    from dataclasses import replace

    from ..errors import InputError
    from . import bake, decimate, uv_atlas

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
                                progress=sub(0.5, 1.0))
    else:
        res = bake.bake_vertex_colors(atlas.loop_uvs, ch.faces, ch.vertex_colors, size=texture_size,
                                      progress=sub(0.5, 1.0))
    meta = dict(ch.metadata)
    meta["texture"] = {"size": int(texture_size), "charts": atlas.chart_count,
                       "coverage": float(res.coverage.mean()), "gutter_px": gutter_px,
                       "chart_separation_px": float(atlas.chart_separation_px)}
    return replace(ch, loop_uvs=atlas.loop_uvs, texture=res.image, metadata=meta)

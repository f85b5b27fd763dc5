"""The fill between vertices: the colour under the photo at a texel, for the bake.

Interpolating vertex colours across a triangle blurs every step of the fill (a waistband, a hem, a sleeve's end)
over the body's vertex spacing, 2-3 cm on the torso. Here a texel instead takes the band colour at its own height
(``texture_fill.Bands``: the step stays where the fill put it), shaded by the light interpolated from the
triangle's corners, plus the corners' residual (their colour minus their band colour: the seen colour, the faded
variation of the garment) interpolated. At a vertex this is its own colour. A triangle whose corners lie in
different parts, or with a corner the labelling coloured (``plain``: its colour is its label's, not its band's),
keeps the plain interpolation of the corners' colours (a part's heights run along its own axis).
"""

import numpy as np

from ...geometry.colour import linear_to_srgb, srgb_to_linear


class TexelFill:
    """Per-vertex parts, heights (the fill's), shading factors and colours of the textured surface, with the
    ``Bands`` the fill looked up; ``on(...)`` gives the texel colours of a (decimated) copy of the surface."""

    def __init__(self, parts, heights, shade, colours, bands, plain=None):
        self.parts = np.asarray(parts, dtype=np.int64)
        self.plain = np.zeros(len(self.parts), bool) if plain is None else np.asarray(plain, dtype=bool)
        self.heights = np.asarray(heights, dtype=np.float64)
        self.shade = np.asarray(shade, dtype=np.float64)
        self.colours = np.asarray(colours, dtype=np.float64)
        self.bands = bands
        self.residual = self.colours - bands(self.parts, self.heights) * self.shade[:, None]

    def on(self, source_verts, source_faces, verts, faces, colours):
        """``under(face, bary) -> (N, 3)`` sRGB for texels of the mesh (``verts``, ``faces``, vertex ``colours``)
        made from the surface by decimation (``source_verts``/``source_faces``: the surface in the same pose, with
        this surface's vertex order). Each new vertex takes the part, height, shading and residual of its closest
        point on the surface (of the corners there in its part)."""
        faces = np.asarray(faces, dtype=np.int64)
        colours = np.asarray(colours, dtype=np.float64)
        if len(verts) == len(self.parts) and np.array_equal(faces, np.asarray(source_faces, dtype=np.int64)):
            parts, s, shade, res, plain = self.parts, self.heights, self.shade, self.residual, self.plain
        else:
            from ...geometry.mesh import vertex_normals
            from ...geometry.proximity import closest_points

            sf = np.asarray(source_faces, dtype=np.int64)
            c = closest_points(np.asarray(source_verts, np.float64), sf, np.asarray(verts, np.float64),
                               query_normals=vertex_normals(np.asarray(verts, np.float64), faces))
            corner = sf[c.face]
            rows = np.arange(len(corner))
            parts = self.parts[corner[rows, np.argmax(c.bary, axis=1)]]
            plain = self.plain[corner[rows, np.argmax(c.bary, axis=1)]]
            w = c.bary * (self.parts[corner] == parts[:, None])       # heights only within the part
            w /= np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
            s = np.einsum("nk,nk->n", w, self.heights[corner])
            shade = np.einsum("nk,nk->n", c.bary, self.shade[corner])
            res = np.einsum("nk,nkc->nc", c.bary, self.residual[corner])
        lin = srgb_to_linear(np.clip(colours[:, :3], 0.0, 1.0))

        def under(face, bary):
            corner = faces[face]
            b = np.asarray(bary, dtype=np.float64)
            pc = parts[corner]
            one = (pc[:, 0] == pc[:, 1]) & (pc[:, 1] == pc[:, 2]) & ~plain[corner].any(axis=1)
            out = np.empty((len(face), 3))
            # corners of different parts: their colours interpolated in linear light (as the bake's vertex colours)
            out[~one] = linear_to_srgb(np.einsum("nk,nkc->nc", b[~one], lin[corner[~one]]))
            cb, bb = corner[one], b[one]
            st = np.einsum("nk,nk->n", bb, s[cb])
            sh = np.einsum("nk,nk->n", bb, shade[cb])
            out[one] = self.bands(pc[one, 0], st) * sh[:, None] + np.einsum("nk,nkc->nc", bb, res[cb])
            return np.clip(out, 0.0, 1.0)
        return under

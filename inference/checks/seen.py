"""The character as the photo saw it: one z-buffer raster of the photo-pose mesh through the photo camera, shared by
the silhouette, texture, face and garment checks.

``PhotoView`` holds, at ``RENDER_SIDE`` pixels on the long side: the face id per pixel (the coverage is
``face_id >= 0``), the photo and the person mask at that size, and per mesh face: its body part, whether the photo
shows it (front-facing and not hidden behind another face), its colour in the character's texture and, where
seen, in the photo (all as CIE Lab).
"""

import numpy as np

from ...geometry.camera import project
from ...geometry.colour import srgb_to_lab
from ...geometry.image import downscale_mask, nearest, resample
from ...geometry.raster import rasterize
from .tuning import RENDER_SIDE, SEEN_DEPTH_M


class PhotoView:
    def __init__(self, posed, faces, fpart, camera, mask=None, photo=None, texture=None, loop_uvs=None,
                 vertex_colors=None):
        H0, W0 = int(camera["height"]), int(camera["width"])
        s = min(1.0, RENDER_SIDE / max(H0, W0))
        self.H, self.W = max(1, int(round(H0 * s))), max(1, int(round(W0 * s)))
        self.scale = np.array([self.W / W0, self.H / H0])
        uv, z = project(posed, camera)
        self.uv = uv * self.scale
        self.depth_ok = z > 0
        self.face_id, _, zbuf = rasterize(self.uv, z, faces, self.H, self.W)
        self.cover = self.face_id >= 0
        self.mask = None if mask is None else (np.asarray(mask, bool) if np.shape(mask) == (self.H, self.W)
                                               else downscale_mask(np.asarray(mask, bool), self.H, self.W))
        self.fpart = fpart
        tri = posed[faces]
        centre_uv = self.centre_uv = self.uv[faces].mean(axis=1)
        centre_z = z[faces].mean(axis=1)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        front = np.einsum("fc,fc->f", n, _camera_centre(camera) - tri.mean(axis=1)) > 0  # faces the camera
        zb, inside = nearest(zbuf, centre_uv)
        self.seen = front & inside & (centre_z <= zb + SEEN_DEPTH_M)
        self.mask_at_faces = (nearest(self.mask, centre_uv)[0] & inside) if self.mask is not None else inside
        self.area = 0.5 * np.linalg.norm(n, axis=1)
        self.tex_lab = _face_colours(faces, texture, loop_uvs, vertex_colors)
        self.photo_lab = None
        if photo is not None:
            photo = np.asarray(photo)
            step = max(1, int(photo.shape[0] / self.H))  # a strided view first, no smaller than the raster: a 24 MP photo is not read whole
            small = resample(photo[::step, ::step, :3].astype(np.float32), self.H, self.W)
            self.photo_small = np.clip(small, 0.0, 1.0)
            self.photo_lab_img = srgb_to_lab(self.photo_small)
            self.photo_lab = nearest(self.photo_lab_img, centre_uv)[0]

    def to_raster(self, xy):
        """Photo pixel coordinates → this raster's."""
        return np.asarray(xy, dtype=np.float64) * self.scale


def _camera_centre(camera):
    """The camera's centre in the body frame: the origin for the built-in camera, −Rᵀt for one with R, t."""
    if "R" in camera or "t" in camera:
        R = np.asarray(camera.get("R", np.diag([1.0, -1.0, -1.0])), dtype=np.float64)
        return -R.T @ np.asarray(camera.get("t", np.zeros(3)), dtype=np.float64)
    return np.zeros(3)


def _face_colours(faces, texture, loop_uvs, vertex_colors):
    """Lab colour of each face: the texture at its UV centre, else the mean of its corners' vertex colours."""
    if texture is not None and loop_uvs is not None:
        tex = np.asarray(texture)
        h, w = tex.shape[:2]
        uv = np.asarray(loop_uvs, dtype=np.float64).mean(axis=1)
        rgb = nearest(tex, np.stack([uv[:, 0] * w, (1.0 - uv[:, 1]) * h], axis=1))[0][:, :3] / 255.0
        return srgb_to_lab(rgb)
    if vertex_colors is not None:
        return srgb_to_lab(np.asarray(vertex_colors, dtype=np.float64)[faces].mean(axis=1))
    return None

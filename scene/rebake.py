"""Re-bake a built character's texture at another size: the photo the character records is projected again onto
the surface, at the new size, through the UV map it already has.

Resampling the 8-bit image would add no detail, so a larger texture would only be larger. Instead every texel
of the new texture is put on the character in its photo pose (the "Photo Pose" track, as the photo saw it) and
looked up in the photo through the character's own photo camera, where the photo shows that point: in front in
the z-buffer of the whole posed character, facing the camera, away from the outline (where the photo's pixels
mix the person with the background). Elsewhere (the back, what an arm hid) the texel keeps the colour of the
existing texture at its UV, so the fill the first bake made is kept. The two are blended by the same weight, so
there is no seam where the photo's view ends.
"""

import json
import os

import bpy
import numpy as np

from ..errors import InputError
from . import build, material
from .assemble import texture_image

FACING_FROM, FACING_TO = 0.15, 0.45   # |cos| of the view angle: the photo's weight ramps from 0 to 1 over this
DEPTH_TOLERANCE = 0.01                # metres behind the z-buffer's front that still count as seen
OUTLINE_PX = 2                        # photo pixels next to the character's outline are not used


def recorded_photo(objs):
    """(photo path, camera dict) the character was built from; InputError naming what is missing."""
    arm = objs.armature
    path = arm.get("charphoto_photo") if arm is not None else None
    camera = arm.get("charphoto_camera") if arm is not None else None
    if not path or not camera:
        raise InputError("This character records no photo and photo camera to re-project: it can only be "
                         "re-baked by building it again from its photo.")
    if not os.path.isfile(path):
        raise InputError(f"Re-bake projects the photo again, and the photo {path} is not there any more: put it "
                         "back at that path (or build the character again from where it is now).")
    return path, json.loads(camera)


def _photo_pose_vertices(objs):
    """The mesh's vertices in the photo pose, in the core's body frame (the armature's own frame, Y up)."""
    arm, mesh = objs.armature, objs.mesh
    ad = arm.animation_data
    track = ad.nla_tracks.get(build.PHOTO_POSE) if ad else None
    if track is None:
        raise InputError("This character has no Photo Pose track, so the photo cannot be projected onto it.")
    saved = {t.name: t.mute for t in ad.nla_tracks}
    solo = [t for t in ad.nla_tracks if t.is_solo]
    action, position = ad.action, arm.data.pose_position
    try:
        for t in ad.nla_tracks:
            t.mute = t is not track
        arm.data.pose_position = "POSE"
        ad.action = None  # rebuilds the depsgraph relations (see scene/build.show_photo_pose)
        deps = bpy.context.evaluated_depsgraph_get()
        deps.update()
        world = build.evaluated_vertices(mesh, deps)
    finally:
        for t in ad.nla_tracks:
            t.mute = saved.get(t.name, t.mute)
        for t in solo:
            t.is_solo = True
        ad.action = action
        arm.data.pose_position = position
        bpy.context.view_layer.update()
    inv = np.array(arm.matrix_world.inverted())
    local = world @ inv[:3, :3].T + inv[:3, 3]
    return build.from_blender(local)


class PhotoProjection:
    """``sampler(positions, normals, face) -> (N, 4)``: the photo's colour and its weight at points of the posed
    character (body frame), for ``texturing.bake.bake_sampler(..., under=...)``."""

    def __init__(self, photo_rgb, camera, verts, faces):
        from ..geometry.raster import rasterize
        from ..geometry.camera import project

        self.rgb, self.camera = photo_rgb, camera
        self.project = project
        h, w = photo_rgb.shape[:2]
        uv, z = project(verts, camera)
        _, _, zbuf = rasterize(uv, z, faces, h, w)
        covered = np.isfinite(zbuf)
        from scipy.ndimage import binary_erosion

        self.inner = binary_erosion(covered, iterations=OUTLINE_PX)
        self.zbuf = zbuf
        R = np.asarray(camera.get("R", np.diag([1.0, -1.0, -1.0])), np.float64)
        t = np.asarray(camera.get("t", np.zeros(3)), np.float64)
        self.centre = -R.T @ t  # the camera's position in the body frame

    def __call__(self, positions, normals, face_index=None):
        from ..geometry.image import sample_pixels

        h, w = self.rgb.shape[:2]
        uv, z = self.project(positions, self.camera)
        c = np.floor(uv[:, 0]).astype(np.int64)
        r = np.floor(uv[:, 1]).astype(np.int64)
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h) & (z > 0)
        cc, rr = np.clip(c, 0, w - 1), np.clip(r, 0, h - 1)
        front = inside & (z <= self.zbuf[rr, cc] + DEPTH_TOLERANCE) & self.inner[rr, cc]
        view = positions - self.centre
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
        facing = -np.einsum("nc,nc->n", normals, view)
        weight = np.clip((facing - FACING_FROM) / (FACING_TO - FACING_FROM), 0.0, 1.0) * front
        out = np.empty((len(positions), 4))
        out[:, :3] = sample_pixels(self.rgb, uv)[:, :3]
        out[:, 3] = weight
        return out


def rebake_texture(objs, size, progress=None):
    """Replace the character's baked image by one of ``size``² texels re-projected from its photo (the existing
    texture where the photo does not show the surface); every user of the old image gets the new one. Returns
    the new image. InputError when the photo it records is gone (naming its path) or the mesh has changed."""
    from ..inference.photo.load import load_photo
    from ..geometry.image import sample_image
    from ..texturing.bake import bake_sampler

    mesh = objs.mesh
    img = texture_image(objs) if mesh is not None else None
    uv_layer = mesh.data.uv_layers.get(material.UV_MAP_NAME) if mesh is not None else None
    if img is None or uv_layer is None:
        raise InputError("This character has no baked texture and UV map to re-bake.")
    me = mesh.data
    sides = np.empty(len(me.polygons), np.int32)
    me.polygons.foreach_get("loop_total", sides)
    if np.any(sides != 3):
        raise InputError("The mesh is no longer all triangles; re-bake needs the original topology.")
    photo_path, camera = recorded_photo(objs)
    photo = load_photo(photo_path)
    if (photo.width, photo.height) != (int(camera["width"]), int(camera["height"])):
        raise InputError(f"The photo {photo_path} is {photo.width}×{photo.height} px now, not the "
                         f"{camera['width']}×{camera['height']} px the character was built from: it has changed.")
    loops = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("vertex_index", loops)
    faces = loops.reshape(-1, 3)
    uv = np.empty(len(me.loops) * 2, np.float32)
    uv_layer.data.foreach_get("uv", uv)
    loop_uvs = uv.reshape(-1, 3, 2).astype(np.float64)
    verts = _photo_pose_vertices(objs)
    old = material.image_to_array(img).astype(np.float32) / np.float32(255.0)

    def under(face, bary):  # the existing texture at the texel's own UV
        at = np.einsum("nk,nkc->nc", bary, loop_uvs[face])
        return sample_image(old, at)[:, :3]

    res = bake_sampler(loop_uvs, faces, verts, PhotoProjection(photo.rgb, camera, verts, faces), size=int(size),
                       progress=progress, under=under)
    name = img.name
    new = material.image_from_array(name, res.image)
    img.user_remap(new)
    bpy.data.images.remove(img)
    new.name = name
    return new

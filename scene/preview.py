"""Preview pictures: the photo beside the character seen from the front and from behind.

Rendering happens in a temporary scene that links the character's collection, so the user's scene,
its render settings and camera are never touched; the temporary scene is removed afterwards.
Workbench with texture colours is fast and runs headless in the PyPI bpy wheel.
"""

import os
import shutil
import tempfile

import bpy
import numpy as np
from mathutils import Matrix, Vector

from .build import evaluated_vertices


def _bbox_world(objs):
    deps = bpy.context.evaluated_depsgraph_get()
    pts = [evaluated_vertices(ob, deps) for ob in objs if ob.type == "MESH"]
    if not pts:
        return np.zeros(3), np.ones(3)
    pts = np.concatenate(pts)
    return pts.min(axis=0), pts.max(axis=0)


def _ortho_camera(scene, lo, hi, behind):
    """An orthographic camera framing the box [lo, hi] from the front (-Y) or from behind (+Y)."""
    centre = (lo + hi) / 2
    size = hi - lo
    data = bpy.data.cameras.new("CharPhoto Preview Camera")
    data.type = "ORTHO"
    data.ortho_scale = float(max(size[2], size[0]) * 1.08)
    data.clip_start, data.clip_end = 0.01, 100.0
    cam = bpy.data.objects.new("CharPhoto Preview Camera", data)
    scene.collection.objects.link(cam)
    dist = float(size[1] + 10.0)
    if behind:
        loc = Vector((centre[0], centre[1] + dist, centre[2]))
        rot = Matrix(((-1, 0, 0), (0, 0, 1), (0, 1, 0)))  # looks along -Y, up +Z
    else:
        loc = Vector((centre[0], centre[1] - dist, centre[2]))
        rot = Matrix(((1, 0, 0), (0, 0, -1), (0, 1, 0)))  # looks along +Y, up +Z
    cam.matrix_world = Matrix.Translation(loc) @ rot.to_4x4()
    return cam


def render_preview(collection, photo_path, out_path, height=768):
    """Write ``out_path``: photo | front | back, each ``height`` px tall. Returns the path."""
    from PIL import Image

    objs = [ob for ob in collection.all_objects if ob.type == "MESH"]
    lo, hi = _bbox_world(objs)
    aspect = float(max(hi[0] - lo[0], 1e-3) / max(hi[2] - lo[2], 1e-3))
    width = int(round(height * min(max(aspect * 1.15, 0.45), 1.2)))

    scene = bpy.data.scenes.new("CharPhoto Preview")
    world = bpy.data.worlds.new("CharPhoto Preview World")
    # the two renders are intermediate files: the system's temporary folder, never the user's
    tmpdir = tempfile.mkdtemp(prefix="charphoto-preview-")
    try:
        scene.collection.children.link(collection)
        world.color = (0.8, 0.8, 0.82)
        scene.world = world
        scene.render.engine = "BLENDER_WORKBENCH"
        # flat light shows the texture's own colours (the bpy wheel's headless studio light renders far darker);
        # cavity shading keeps the shape readable
        scene.display.shading.light = "FLAT"
        scene.display.shading.color_type = "TEXTURE"
        scene.display.shading.show_cavity = True
        scene.display.shading.cavity_type = "BOTH"
        scene.display.shading.show_shadows = False
        scene.display.render_aa = "8"
        scene.display_settings.display_device = "sRGB"
        scene.view_settings.view_transform = "Standard"
        scene.render.resolution_x, scene.render.resolution_y = width, height
        scene.render.resolution_percentage = 100
        scene.render.film_transparent = False
        scene.render.image_settings.file_format = "PNG"
        shots = []
        for behind in (False, True):
            cam = _ortho_camera(scene, lo, hi, behind)
            scene.camera = cam
            path = os.path.join(tmpdir, f"{'back' if behind else 'front'}.png")
            scene.render.filepath = path
            bpy.ops.render.render(write_still=True, scene=scene.name)
            shots.append(path)
            cam_data = cam.data
            bpy.data.objects.remove(cam)
            bpy.data.cameras.remove(cam_data)
        panels = []
        if photo_path and os.path.isfile(photo_path):
            from ..inference.photo.load import upright_image

            im = upright_image(photo_path)  # EXIF orientation applied, sRGB, as the reconstruction saw it
            panels.append(im.resize((max(1, round(im.width * height / im.height)), height)))
        for p in shots:
            with Image.open(p) as im:
                panels.append(im.convert("RGB"))
        sheet = Image.new("RGB", (sum(p.width for p in panels), height), (255, 255, 255))
        x = 0
        for p in panels:
            sheet.paste(p, (x, 0))
            x += p.width
        sheet.save(out_path)
        return out_path
    finally:
        bpy.data.scenes.remove(scene)
        bpy.data.worlds.remove(world)
        shutil.rmtree(tmpdir, ignore_errors=True)

"""Blender side of the texture: the baked image (packed into the .blend), its PNG export, the material.

Conventions (see ``texturing/__init__.py``):
- The texture array is (H, W, 4) uint8, sRGB-encoded, **row 0 = top**. ``Image.pixels`` starts at the
  *bottom* row, so rows are flipped on the way in and out. The image is a byte image in the sRGB colour space
  (what Blender's Image Texture node expects for a base colour), with alpha.
- The UV map is called ``UVMap`` (``UV_MAP_NAME``): Blender's own default name, the one the glTF and FBX
  exporters and most add-ons look for first. The material names it explicitly through a UV Map node, so a
  second UV map added later by the user does not change what the texture uses.
- The material is a Principled BSDF whose Base Color (and Alpha) come from the image; roughness 0.6 and
  specular left at Blender's default, as a neutral skin/cloth starting point.
"""

import os

import bpy
import numpy as np

from ..errors import InputError

UV_MAP_NAME = "UVMap"


def set_uv_map(mesh, loop_uvs, name=UV_MAP_NAME):
    """Create (or replace) the UV map ``name`` on ``mesh`` from per-corner UVs (F, 3, 2); make it active."""
    uv = np.asarray(loop_uvs, dtype=np.float32)
    if uv.shape != (len(mesh.polygons), 3, 2) or len(mesh.loops) != uv.shape[0] * 3:
        raise InputError(f"UVs {uv.shape} do not match the mesh ({len(mesh.polygons)} triangles).")
    layer = mesh.uv_layers.get(name) or mesh.uv_layers.new(name=name)
    layer.data.foreach_set("uv", uv.ravel())
    mesh.uv_layers.active = layer
    layer.active_render = True
    return layer


def image_from_array(name, rgba, pack=True):
    """A Blender image from an (H, W, 4) (or (H, W, 3)) uint8 sRGB array, row 0 = top; packed if ``pack``."""
    arr = np.asarray(rgba)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.dtype != np.uint8:
        raise InputError(f"A texture must be an (H, W, 4) uint8 image, got {arr.shape} {arr.dtype}.")
    if arr.shape[2] == 3:
        arr = np.concatenate([arr, np.full(arr.shape[:2] + (1,), 255, np.uint8)], axis=2)
    h, w = arr.shape[:2]
    img = bpy.data.images.new(name, width=w, height=h, alpha=True, float_buffer=False)
    img.colorspace_settings.name = "sRGB"
    img.alpha_mode = "STRAIGHT"
    img.pixels.foreach_set((arr[::-1].astype(np.float32) * np.float32(1.0 / 255.0)).ravel())
    img.update()
    if pack:
        img.pack()  # a generated image is packed as PNG data inside the .blend
    return img


def image_to_array(image):
    """The image's pixels as (H, W, 4) uint8, row 0 = top (values as stored: sRGB bytes for byte images)."""
    w, h = image.size
    buf = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(buf)
    return np.round(np.clip(buf.reshape(h, w, 4)[::-1], 0.0, 1.0) * 255.0).astype(np.uint8)


def save_texture_png(image, path):
    """Write a Blender image (or an (H, W, 4) uint8 array, row 0 = top) to ``path`` as PNG; returns ``path``.

    Written with Pillow from the pixel values, so no view transform or file path of the Blender image changes.
    """
    from PIL import Image as PILImage

    arr = image_to_array(image) if isinstance(image, bpy.types.Image) else np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.dtype != np.uint8:
        raise InputError(f"Cannot save a texture of shape {arr.shape} {arr.dtype} as PNG.")
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    PILImage.fromarray(np.ascontiguousarray(arr)).save(path, format="PNG")
    return path


def _node_tree(mat):
    if mat.node_tree is None:  # Blender 4.5 (5.0 always has a node tree; use_nodes is deprecated there)
        mat.use_nodes = True
    return mat.node_tree


def build_material(name, image=None, uv_map=UV_MAP_NAME, vertex_color_layer=None):
    """A Principled BSDF material: Base Color from ``image`` through the UV map ``uv_map`` (or from the colour
    attribute ``vertex_color_layer`` when there is no image). Returns the material."""
    mat = bpy.data.materials.new(name)
    tree = _node_tree(mat)
    nodes, links = tree.nodes, tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.location = (0, 0)
    bsdf.inputs["Roughness"].default_value = 0.6
    links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    if image is not None:
        tex = nodes.new("ShaderNodeTexImage")
        tex.name = tex.label = "CharPhoto Texture"
        tex.image = image
        tex.interpolation = "Linear"
        tex.extension = "EXTEND"
        tex.location = (-350, 0)
        uv = nodes.new("ShaderNodeUVMap")
        uv.uv_map = uv_map
        uv.location = (-600, 0)
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        nodes.active = tex
    elif vertex_color_layer:
        col = nodes.new("ShaderNodeVertexColor")
        col.layer_name = vertex_color_layer
        col.location = (-350, 0)
        links.new(col.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def assign_material(obj, mat):
    """Put ``mat`` in the first material slot of ``obj``'s mesh (replacing what was there)."""
    mats = obj.data.materials
    if len(mats):
        mats[0] = mat
    else:
        mats.append(mat)
    return mat


def texture_mesh(obj, texture, loop_uvs=None, name=None, uv_map=UV_MAP_NAME, pack=True):
    """UV map (when ``loop_uvs`` given), packed image and material on a mesh object in one call.

    Returns (material, image).
    """
    name = name or obj.name
    if loop_uvs is not None:
        set_uv_map(obj.data, loop_uvs, uv_map)
    image = image_from_array(f"{name} Texture", texture, pack=pack)
    mat = build_material(f"{name} Material", image=image, uv_map=uv_map)
    assign_material(obj, mat)
    return mat, image

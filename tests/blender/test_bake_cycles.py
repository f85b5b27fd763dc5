"""Our texture bake against Blender's own Cycles bake, and the material/image the Blender layer builds.

The oracle: Cycles bakes type EMIT from a colour attribute through an Emission shader, on the same mesh and
UVs, 16 samples per texel so its in-texel jitter averages to the texel centre. The colours go in through
Blender's own sRGB conversion (``color_srgb``) and come out of an sRGB byte image that Blender encodes, so the
oracle shares no colour code with ours. Tolerance: over texels whose 3x3 neighbourhood lies inside the UV
triangles (edge texels depend on each rasteriser's edge rule), |ours - Cycles| in sRGB bytes has mean <= 0.5
and max <= 1.5 (both images are quantised to bytes).
"""

import importlib

import bpy
import numpy as np
import pytest
from scipy import ndimage

SIZE = 256


def _core(addon, name):
    return importlib.import_module(f"{addon.__name__}.texturing.{name}")


def _material_mod(addon):
    return importlib.import_module(f"{addon.__name__}.scene.material")


def _icosphere(subdiv=3):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    for _ in range(subdiv):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = len(v) + inv.reshape(3, -1).T  # midpoints of edges (01, 12, 20)
        v = np.concatenate([v, v[uniq].mean(axis=1)])
        a, b, c = f.T
        m01, m12, m20 = mid.T
        f = np.concatenate([np.stack([a, m01, m20], 1), np.stack([b, m12, m01], 1),
                            np.stack([c, m20, m12], 1), np.stack([m01, m12, m20], 1)])
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def _colors(v):
    return np.stack([0.5 + 0.4 * np.sin(1.3 * v[:, 0] + 0.2), 0.5 + 0.4 * np.cos(1.1 * v[:, 1]),
                     0.5 + 0.4 * np.sin(1.2 * v[:, 2] - 0.4)], axis=1).astype(np.float32)


def _mesh_object(v, f, name="BakeMesh"):
    me = bpy.data.meshes.new(name)
    me.from_pydata(v.tolist(), [], f.tolist())
    me.update()
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    return obj


@pytest.fixture
def sphere_setup(addon, clean_scene):
    v, f = _icosphere(3)  # 1280 faces
    atlas = _core(addon, "uv_atlas").build_atlas(v, f, texture_size=SIZE, gutter_px=2)
    obj = _mesh_object(v, f)
    # from_pydata keeps face and corner order, so loops are faces.ravel()
    loops = np.empty(len(obj.data.loops), dtype=np.int32)
    obj.data.loops.foreach_get("vertex_index", loops)
    assert np.array_equal(loops, f.ravel())
    _material_mod(addon).set_uv_map(obj.data, atlas.loop_uvs)
    return v, f, atlas, obj


def _cycles_emit_bake(obj, col):
    """Cycles' EMIT bake of the sRGB vertex colours ``col`` (given to Blender as sRGB, stored linear) into an sRGB
    byte image; returns (sRGB in byte units (H, W, 3), filled mask (H, W)), row 0 = top."""
    me = obj.data
    attr = me.color_attributes.new(name="Col", type="FLOAT_COLOR", domain="POINT")
    # Blender's own sRGB → linear conversion (color_srgb), not ours: the oracle shares no colour code with us
    srgb = np.concatenate([col, np.ones((len(col), 1))], axis=1).astype(np.float32)
    attr.data.foreach_set("color_srgb", srgb.ravel())

    mat = bpy.data.materials.new("EmitBake")
    if mat.node_tree is None:
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emit = nodes.new("ShaderNodeEmission")
    vc = nodes.new("ShaderNodeVertexColor")
    vc.layer_name = "Col"
    links.new(vc.outputs["Color"], emit.inputs["Color"])
    emit.inputs["Strength"].default_value = 1.0
    links.new(emit.outputs["Emission"], out.inputs["Surface"])
    # a byte image in sRGB: Blender encodes the baked linear radiance to sRGB bytes itself
    target = bpy.data.images.new("CyclesBake", SIZE, SIZE, alpha=True, float_buffer=False)
    target.colorspace_settings.name = "sRGB"
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = target
    nodes.active = tex
    me.materials.append(mat)

    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = False
    scene.render.bake.margin = 0
    scene.render.bake.use_clear = True
    scene.render.bake.target = "IMAGE_TEXTURES"
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert bpy.ops.object.bake(type="EMIT") == {"FINISHED"}

    px = np.empty(SIZE * SIZE * 4, dtype=np.float32)
    target.pixels.foreach_get(px)
    px = px.reshape(SIZE, SIZE, 4)[::-1]  # Blender rows run bottom-up; byte images hold sRGB / 255
    return px[:, :, :3] * 255.0, px[:, :, 3] > 0


def _compare(ours, cyc, cyc_filled):
    interior = ndimage.binary_erosion(ours.coverage, structure=np.ones((3, 3), bool))
    assert interior.sum() > 0.2 * ours.coverage.sum()
    assert np.all(cyc_filled[interior])  # Cycles filled the texels we call covered (up to the edge rule)
    return np.abs(ours.image[:, :, :3].astype(np.float64) - cyc)[interior]


def test_bake_matches_cycles_emit(addon, sphere_setup):
    v, f, atlas, obj = sphere_setup
    bake = _core(addon, "bake")
    col = _colors(v)
    ours = bake.bake_vertex_colors(atlas.loop_uvs, f, col, size=SIZE)
    diff = _compare(ours, *_cycles_emit_bake(obj, col))
    print(f"ours vs Cycles EMIT: mean {diff.mean():.3f}, max {diff.max():.3f} sRGB bytes")
    assert diff.mean() <= 0.5, diff.mean()
    assert diff.max() <= 1.5, diff.max()


def test_bake_interpolates_like_cycles_on_high_contrast(addon, clean_scene):
    """Large triangles with black/white corners: interpolating in sRGB instead of linear light would be off
    by tens of bytes mid-triangle; ours must agree with Cycles to about a byte."""
    v, f = _icosphere(1)  # 80 faces
    obj = _mesh_object(v, f, "Contrast")
    atlas = _core(addon, "uv_atlas").build_atlas(v, f, texture_size=SIZE, gutter_px=2)
    _material_mod(addon).set_uv_map(obj.data, atlas.loop_uvs)
    rng = np.random.default_rng(7)
    col = np.where(rng.random((len(v), 3)) < 0.5, 0.05, 0.95).astype(np.float32)
    bake = _core(addon, "bake")
    ours = bake.bake_vertex_colors(atlas.loop_uvs, f, col, size=SIZE)
    diff = _compare(ours, *_cycles_emit_bake(obj, col))
    assert diff.mean() <= 0.5, diff.mean()
    assert np.percentile(diff, 99.9) <= 2.0, np.percentile(diff, 99.9)


def test_material_image_packed_and_linked(addon, sphere_setup, tmp_path):
    v, f, atlas, obj = sphere_setup
    mm = _material_mod(addon)
    rng = np.random.default_rng(3)
    tex = rng.integers(0, 256, size=(64, 32, 4), dtype=np.uint8)
    tex[0, 0] = (255, 0, 0, 255)     # top-left texel red
    tex[-1, 0] = (0, 0, 255, 255)    # bottom-left texel blue
    mat, img = mm.texture_mesh(obj, tex, loop_uvs=atlas.loop_uvs, name="Hero")

    assert obj.data.uv_layers.active.name == mm.UV_MAP_NAME == "UVMap"
    assert obj.data.materials[0] == mat and obj.active_material == mat
    assert img.packed_file is not None and img.size[:] == (32, 64)
    assert img.colorspace_settings.name == "sRGB" and not img.is_float
    # pixels as Blender stores them: bottom row first, bytes exactly as given
    px = np.empty(32 * 64 * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    stored = np.round(px.reshape(64, 32, 4) * 255).astype(np.uint8)
    assert np.array_equal(stored[::-1], tex)
    assert tuple(stored[0, 0]) == (0, 0, 255, 255)

    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    assert out.inputs["Surface"].links[0].from_node == bsdf
    base = bsdf.inputs["Base Color"].links[0].from_node
    assert base.type == "TEX_IMAGE" and base.image == img
    uvnode = base.inputs["Vector"].links[0].from_node
    assert uvnode.type == "UVMAP" and uvnode.uv_map == "UVMap"

    # PNG export: the same bytes, row 0 = top, and the Blender image still packed and unchanged
    from PIL import Image

    path = mm.save_texture_png(img, str(tmp_path / "out" / "hero.png"))
    back = np.asarray(Image.open(path))
    assert np.array_equal(back, tex)
    assert img.packed_file is not None and img.filepath == ""

    # survives a save/reload of the .blend as packed data
    blend = str(tmp_path / "packed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    img2 = bpy.data.images["Hero Texture"]
    assert img2.packed_file is not None
    px2 = np.empty(32 * 64 * 4, dtype=np.float32)
    img2.pixels.foreach_get(px2)
    assert np.array_equal(np.round(px2.reshape(64, 32, 4) * 255).astype(np.uint8)[::-1], tex)

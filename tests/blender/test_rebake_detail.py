"""Re-bake re-projects the photo: a 4096² re-bake of a character whose photo has fine detail holds more of it
than the 1024² texture it replaces (a resampled 1024² image would hold exactly as much), and a photo that is gone
is named in the message.

The character is the learned stand-in job with a 4× larger photo (1440×1920) painted with fine noise inside the
person: the first bake (1024², from the stand-in PIFu's smooth vertex colours) has none of it."""

import importlib
import os
import shutil

import bpy
import numpy as np
import pytest

import onnx  # noqa: F401
from learned_job import write_learned_job


def _mod(addon, name):
    return importlib.import_module(f"{addon.__name__}.{name}")


@pytest.fixture(scope="module")
def detailed_job(addon, repo_root, tmp_path_factory):
    from PIL import Image

    job = write_learned_job(str(tmp_path_factory.mktemp("rebake")), lambda n: _mod(addon, n),
                            repo_root / "build" / "test-fixtures")
    mask = np.asarray(Image.open(job.photo))[..., 3] > 127
    big = np.repeat(np.repeat(mask, 4, axis=0), 4, axis=1)
    rng = np.random.default_rng(26)
    noise = rng.random((big.shape[0] // 2, big.shape[1] // 2, 3))  # 2 px grains: finer than the 1024² texture
    rgb = np.repeat(np.repeat(noise, 2, axis=0), 2, axis=1) * 0.8 + 0.1
    rgba = np.dstack([np.round(rgb * 255).astype(np.uint8), np.where(big, 255, 0).astype(np.uint8)])
    Image.fromarray(rgba, "RGBA").save(job.photo)
    return job


@pytest.fixture
def character(addon, clean_scene, detailed_job):
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    saved = prefs.models_dir, prefs.smpl_file
    prefs.models_dir, prefs.smpl_file = detailed_job.models_dir, detailed_job.smpl
    try:
        assert bpy.ops.charphoto.add_character(filepath=detailed_job.photo, path="learned", texture_size="1024",
                                               target_faces=4000) == {"FINISHED"}
    finally:
        prefs.models_dir, prefs.smpl_file = saved
    arm = bpy.context.view_layer.objects.active
    return arm, next(o for o in arm.children if o.type == "MESH")


def _texture(addon, mesh):
    img = next(n.image for n in mesh.active_material.node_tree.nodes if n.type == "TEX_IMAGE")
    return _mod(addon, "scene.material").image_to_array(img)[..., :3].astype(np.float64) / 255.0


def _chart_interior(addon, mesh, side=4096, margin=6):
    """Texels at least ``margin`` texels inside the UV charts at ``side``² (chart edges and the gutter fill make
    steps of their own, whatever the texture holds)."""
    from scipy.ndimage import binary_erosion

    me = mesh.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers.active.data.foreach_get("uv", uv)
    t = _mod(addon, "texturing.bake").rasterize(uv.reshape(-1, 3, 2), side)
    covered = np.zeros((side, side), bool)
    covered[t.rows, t.cols] = True
    return binary_erosion(covered, iterations=margin)


def _high_frequency_energy(img, interior, side=4096):
    """Mean squared difference from a 2-texel blur inside the charts, on the image brought to ``side``²
    (bilinear)."""
    from PIL import Image
    from scipy.ndimage import gaussian_filter

    if img.shape[0] != side:
        img = np.dstack([np.asarray(Image.fromarray(img[..., c].astype(np.float32)).resize((side, side),
                                                                                         Image.BILINEAR))
                         for c in range(3)])
    return float(np.mean(((img - gaussian_filter(img, sigma=(2, 2, 0))) ** 2)[interior]))


def test_a_4096_rebake_has_more_detail_than_the_1024_it_replaces(addon, character):
    """First re-baked at 1024² (the photo's detail, as much as 1024² holds), then at 4096²: the larger one holds
    more of the photo's fine detail than the 1024² texture it replaces."""
    arm, mesh = character
    interior = _chart_interior(addon, mesh)
    first = _high_frequency_energy(_texture(addon, mesh), interior)
    assert bpy.ops.charphoto.rebake(size="1024") == {"FINISHED"}
    e1024 = _high_frequency_energy(_texture(addon, mesh), interior)
    assert bpy.ops.charphoto.rebake(size="4096") == {"FINISHED"}
    after_img = _texture(addon, mesh)
    assert after_img.shape[:2] == (4096, 4096)
    e4096 = _high_frequency_energy(after_img, interior)
    print(f"high-frequency energy: first bake {first:.2e}, 1024² re-bake {e1024:.2e}, 4096² re-bake {e4096:.2e} "
          f"({e4096 / e1024:.1f}× the 1024²)")
    assert e1024 > 3 * first  # the re-bake projects the photo (the first bake had only smooth vertex colours)
    assert e4096 > 1.5 * e1024


def test_rebake_names_a_photo_that_is_gone(addon, character, detailed_job, tmp_path):
    moved = tmp_path / "elsewhere.png"
    shutil.move(detailed_job.photo, moved)
    try:
        with pytest.raises(RuntimeError, match=f"the photo {detailed_job.photo} is not there any more"):
            bpy.ops.charphoto.rebake(size="2048")
    finally:
        shutil.move(moved, detailed_job.photo)
    assert os.path.isfile(detailed_job.photo)

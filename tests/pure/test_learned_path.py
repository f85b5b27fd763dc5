"""The learned path end to end with stand-in models (capsule occupancy around a posed synthetic SMPL body,
an HMR stand-in returning known parameters): alignment, weights, un-posing and re-posing."""

import dataclasses

import numpy as np
import pytest

from character_from_photo.errors import InputError
from character_from_photo.inference.learned import hmr, path as learned_path, pifu
from character_from_photo.inference.photo.load import Photo
from character_from_photo.rigging.body import smpl
from character_from_photo.rigging import unpose
from character_from_photo.geometry.rotations import rodrigues

pytest.importorskip("onnx")
import learned_standins as S  # noqa: E402  (tests/fixtures)
import synthetic_smpl  # noqa: E402
from surface_distance import clothing_kept, distance_to_surface  # noqa: E402

RES = 128


@pytest.fixture(scope="module")
def model(repo_root):
    return smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])


@pytest.fixture(scope="module")
def scene(model, tmp_path_factory):
    return S.learned_scene(model, rodrigues, str(tmp_path_factory.mktemp("standins")), Photo, crop_link)


def crop_link(mask):
    """The runner's two windows (each checked against its upstream crop in test_learned_goldens)."""
    return hmr.crop_to_crop(hmr.spin_box(mask), pifu.person_box(mask))


@pytest.fixture(scope="module")
def result(scene, model):
    return learned_path.reconstruct(scene.photo, scene.folder, model, resolution=RES, name="Standin")


def test_camera_alignment_is_exact(scene, model):
    """Without refinement, HMR's camera alone places the body: the known similarity (to float32 rounding
    of the camera the ONNX stand-in returns). SPIN's window can be a pixel off square; the depth scale is
    the mean of the two axes', so the translation may differ by that anisotropy times the body's offset."""
    res = learned_path.reconstruct(scene.photo, scene.folder, model, resolution=64, refine=False)
    sim = res.alignment
    assert abs(sim.scale - scene.sigma) < 1e-6 and np.abs(sim.R - np.eye(3)).max() < 1e-12
    aniso = float(np.abs(scene.crop_scales - scene.crop_scales.mean()).max() / scene.crop_scales.mean())
    assert np.abs(sim.t - scene.tau).max() < 1e-5 + aniso * scene.sigma * 0.2
    voxel_m = (2.0 / 64) / scene.sigma
    assert np.abs(scene.world_body.sdf(res.world_verts)).max() < 1.5 * voxel_m


def test_the_two_windows_differ_and_are_linked(scene):
    """PIFu's window (1.138 x height) and SPIN's (1.2 x the larger side) are not the same, so the camera must
    be carried across: with one shared window assumed, the placement would be off."""
    a, b = crop_link(scene.photo.mask)
    assert np.abs(a - 1).max() > 0.03 or np.abs(b).max() > 0.01


def test_refined_alignment_stays_near_the_truth(scene, result):
    sim = result.alignment
    # the clothed surface is not the body's, so ICP may move a little; it must not wander off
    assert abs(sim.scale / scene.sigma - 1) < 0.03
    assert np.abs(sim.R - np.eye(3)).max() < 0.03
    assert np.abs(sim.t - scene.tau).max() < 0.03
    assert result.stats["rms_after"] <= result.stats["rms_before"]


def test_refinement_fixes_a_wrong_camera(scene, model, result, tmp_path):
    s, tx, ty = scene.camera
    S.hmr_model(tmp_path / "hmr.onnx", scene.rot_cam, scene.betas, (1.08 * s, tx + 0.04, ty - 0.03))
    errs, sims = {}, {}
    for refine in (False, True):
        res = learned_path.reconstruct(scene.photo, scene.folder, model, resolution=RES, refine=refine,
                                       paths={"hmr": str(tmp_path / "hmr.onnx")})
        errs[refine] = np.abs(scene.world_body.sdf(res.world_verts)).mean()
        sims[refine] = res.alignment
    truth = np.abs(scene.world_body.sdf(result.world_verts)).mean()  # refined from the right camera
    assert errs[False] > 3 * truth
    assert errs[True] < 1.5 * truth
    assert abs(sims[True].scale / result.alignment.scale - 1) < 0.01
    assert np.abs(sims[True].t - result.alignment.t).max() < 0.01


def _surface_offset(verts, body_verts, body_faces):
    """Signed distance of ``verts`` from the body surface (outside > 0), by dense surface samples
    (tests/fixtures/surface_distance.py; independent of the rigging core's closest-point search)."""
    return distance_to_surface(verts, body_verts, body_faces, signed=True)


def test_unposed_character_keeps_its_clothing_on_the_rest_body(scene, model, result):
    """Oracle: SMPL's own rest-pose body (model.forward with the rest rotations; SMPL is checked against smplx).
    Un-posing moves every clothed vertex with its bones, so its height above the body surface is kept: the
    rest mesh lies on the rest body as the photo mesh lies on the photo body. A wrong set of weights (the
    broken variant: weights of random bones) tears the rest mesh off the body."""
    ch = result.character
    ch.validate()
    assert ch.n_joints == 24 and ch.joint_names == list(model.joint_names)
    w = ch.skin_weights
    assert np.allclose(w.sum(1), 1, atol=1e-5) and w.shape[1] == 4
    photo_body = model.forward(scene.betas, scene.rot_world)
    rest_body = model.forward(scene.betas, result.rig.rest_rotmats)
    before = _surface_offset(result.world_verts, photo_body.verts, model.faces)
    after = _surface_offset(ch.rest_verts, rest_body.verts, model.faces)
    change = np.abs(after - before)
    print("clothing height change (mm), quantiles 50/80/90/95/99:", np.round(1000 * np.quantile(change, [.5, .8, .9, .95, .99]), 1))
    assert clothing_kept(change)
    # the rest pose is upright and facing +Z: head above the feet, the left hand on +x
    names = ch.joint_names
    assert ch.rest_joints[names.index("head"), 1] > ch.rest_joints[names.index("left_ankle"), 1] + 1.0
    assert ch.rest_joints[names.index("left_wrist"), 0] > 0.3


def test_unposing_with_wrong_weights_fails_the_clothing_check(scene, model, result):
    """The broken variant: the same un-posing with each vertex's weights moved to random bones."""
    rng = np.random.default_rng(0)
    skin = result.rig.skin
    wrong = dataclasses.replace(skin, indices=rng.integers(0, 24, skin.indices.shape).astype(skin.indices.dtype))
    rig = unpose.unpose(model, scene.betas, scene.rot_world, None, result.world_verts, result.surface.faces,
                        skin=wrong)
    before = _surface_offset(result.world_verts, model.forward(scene.betas, scene.rot_world).verts, model.faces)
    after = _surface_offset(rig.rest_verts, model.forward(scene.betas, rig.rest_rotmats).verts, model.faces)
    change = np.abs(after - before)
    print("random weights: clothing height change (mm), quantiles 50/80/90/95/99:", np.round(1000 * np.quantile(change, [.5, .8, .9, .95, .99]), 1))
    assert not clothing_kept(change)


def test_vertex_colours_are_the_colour_model_at_the_vertices(result):
    p = result.surface.vertices
    expected = np.clip(np.stack([0.5 + 0.4 * p[:, 1], np.full(len(p), 0.5), 0.5 - 0.4 * p[:, 2]], 1), 0, 1)
    assert np.abs(result.character.vertex_colors - expected).max() < 1e-5


def test_no_mask_is_an_input_error(scene, model):
    photo = Photo("x.png", scene.photo.rgb, None, None)
    with pytest.raises(InputError, match="mask"):
        learned_path.reconstruct(photo, scene.folder, model, resolution=64)

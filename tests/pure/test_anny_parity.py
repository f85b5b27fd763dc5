"""Our numpy Anny (shipped assets) against the ``anny`` package's own torch forward, plus asset integrity."""

import io
import json
import os
import pickle
import shutil
import zipfile

import numpy as np
import pytest

from character_from_photo.errors import AssetError, ModelError
from character_from_photo import asset_files as assets
from character_from_photo.rigging.body.anny import ANNY_FROM_OURS, PHENOTYPES, load_anny

TOL = 1e-5


@pytest.fixture(scope="module")
def ours():
    return load_anny()


@pytest.fixture(scope="module")
def reference():
    pytest.importorskip("torch")
    anny = pytest.importorskip("anny")
    # "original" blend shapes (the exact phenotype interpolation), dense torch LBS
    return anny.Anny(phenotype_blendshapes="original", skinning_method="lbs", pose_parameterization="local-bone")


def _random_case(rng, batch, n_bones):
    import roma
    import torch

    shape = rng.uniform(0.0, 1.0, (batch, len(PHENOTYPES)))
    shape[0] = [0.0, 0.0, 1.0, 1.0, 0.0, 1.0]     # corners: male newborn, extreme muscle/weight
    shape[1, 1] = 0.05                             # between newborn and baby
    D = np.tile(np.eye(4), (batch, n_bones, 1, 1))
    D[:, :, :3, :3] = roma.rotvec_to_rotmat(torch.tensor(rng.normal(0, 0.35, (batch, n_bones, 3)))).numpy()
    D[:, 0, :3, 3] = rng.normal(0, 0.5, (batch, 3))
    return shape, D


@pytest.mark.slow  # the package builds (and caches) its model data on first use, ~90 s
@pytest.mark.oracle
def test_forward_matches_anny_package(ours, reference):
    import torch

    assert list(reference.bone_labels) == list(ours.joint_names)
    assert list(reference.bone_parents) == list(ours.parents)
    rng = np.random.default_rng(7)
    shape, D = _random_case(rng, 3, len(ours.parents))
    out = reference(pose_parameters=torch.tensor(D),
                    phenotype_kwargs={n: torch.tensor(shape[:, i]) for i, n in enumerate(PHENOTYPES)})
    ref_verts = out["vertices"].numpy() @ ANNY_FROM_OURS          # anny frame (Z up) -> ours (Y up)
    ref_joints = out["bone_poses"].numpy()[:, :, :3, 3] @ ANNY_FROM_OURS
    for b in range(len(shape)):
        posed = ours.forward_anny(shape[b], D[b], "local-bone")
        assert np.abs(posed.verts - ref_verts[b]).max() < TOL
        assert np.abs(posed.joints - ref_joints[b]).max() < TOL
    # the world-aligned ("local-ref") parameterization maps the same way
    Dref = D.copy()
    U = ANNY_FROM_OURS @ ours.reference_orientations
    Dref[:, :, :3, :3] = U @ D[:, :, :3, :3] @ np.swapaxes(U, -1, -2)
    Dref[:, 0, :3, :3] = D[:, 0, :3, :3]
    posed = ours.forward_anny(shape[2], Dref[2], "local-ref")
    assert np.abs(posed.verts - ref_verts[2]).max() < TOL

    # rest pose: identity rotations give the rest vertices (BodyModel convention)
    verts, heads = ours.shaped(shape[1])
    posed = ours.forward(shape[1], np.tile(np.eye(3), (len(ours.parents), 1, 1)))
    assert np.abs(posed.verts - verts).max() < 1e-12 and np.abs(posed.joints - heads).max() < 1e-12
    coeffs = reference._get_phenotype_blendshape_coefficients(
        torch.tensor(shape), torch.zeros(len(shape), 0), torch.zeros(len(shape), 0))
    rest = reference.get_rest_model(coeffs)
    v, h, _, R = ours.rest_state(shape)
    assert np.abs(rest["rest_vertices"].numpy() @ ANNY_FROM_OURS - v).max() < TOL
    assert np.abs(rest["rest_bone_heads"].numpy() @ ANNY_FROM_OURS - h).max() < TOL
    assert np.abs(ANNY_FROM_OURS @ R - rest["rest_bone_poses"].numpy()[:, :, :3, :3]).max() < 1e-6

    # COCO keypoints through the package's regressor
    import anny

    kp = anny.KeypointsRegressor.coco(reference)
    ref_kp = kp(out).numpy() @ ANNY_FROM_OURS
    posed = ours.forward_anny(shape[0], D[0])
    assert np.abs(ours.keypoints(posed.verts, "all") - ref_kp[0]).max() < TOL
    assert list(kp.labels[:17]) == list(ours.keypoint_labels[:17])


@pytest.mark.slow
@pytest.mark.oracle
def test_mesh_matches_anny_package(ours, reference):
    assert np.abs(reference.template_vertices.numpy() @ ANNY_FROM_OURS - ours.template).max() < 1e-12
    assert np.abs(reference.texture_coordinates.numpy() - ours.uvs).max() < 1e-6
    assert np.array_equal(reference.face_texture_coordinate_indices.numpy() >= 0, ours.face_uv_index >= 0)
    ref_faces = reference.faces.numpy()
    assert ref_faces.shape == ours.faces.shape
    # same quads, split the same way except on exact diagonal ties (a handful of eye/tongue quads)
    same = (ref_faces == ours.faces).all(1).reshape(-1, 2).all(1)
    assert same.mean() > 0.999
    for q in np.nonzero(~same)[0]:
        assert set(ref_faces[2 * q: 2 * q + 2].ravel()) == set(ours.faces[2 * q: 2 * q + 2].ravel())
    np.testing.assert_allclose(ours.weights.sum(1), 1.0, atol=1e-12)
    ref_w = np.zeros_like(ours.weights)
    np.add.at(ref_w, (np.arange(len(ref_w))[:, None], reference.vertex_bone_indices.numpy()),
              reference.vertex_bone_weights.numpy())
    assert np.abs(ref_w - ours.weights).max() < 1e-12


def _copy_assets(tmp_path):
    dst = tmp_path / "assets"
    shutil.copytree(os.path.join(assets.ASSETS_DIR, "anny"), dst / "anny")
    return dst


def test_damaged_asset_is_named(tmp_path):
    root = _copy_assets(tmp_path)
    path = root / "anny" / "anny.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(AssetError, match="anny/anny.npz"):
        assets.verified_path("anny", "anny.npz", assets_dir=str(root))
    # the intact file of the same family still verifies
    assert assets.verified_path("anny", "anny_coco.npz", assets_dir=str(root))


def test_provenance_records_every_asset():
    record = assets.provenance("anny")
    files = {f["file"]: f for f in record["files"]}
    assert set(files) == {"anny.npz", "anny_coco.npz"}
    for f in files.values():
        assert f["source_package"] == "anny" and f["version"] == "0.6.2" and len(f["wheel_sha256"]) == 64
        assert assets.sha256_file(os.path.join(assets.ASSETS_DIR, "anny", f["file"])) == f["sha256"]


def _torch_zip(pickle_bytes, storages=()):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("archive/data.pkl", pickle_bytes)
        zf.writestr("archive/byteorder", "little")
        for key, raw in storages:
            zf.writestr(f"archive/data/{key}", raw)
    return buf.getvalue()


class _Payload:
    def __reduce__(self):
        return (os.system, ("touch /tmp/charphoto_pwned_anny",))


def test_restricted_pth_reader_refuses_foreign_globals(tmp_path):
    import importlib.util
    import pathlib

    spec = importlib.util.spec_from_file_location(
        "build_anny", pathlib.Path(__file__).resolve().parents[2] / "tools" / "build_anny.py")
    build_anny = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_anny)

    marker = "/tmp/charphoto_pwned_anny"
    if os.path.exists(marker):
        os.remove(marker)
    evil = _torch_zip(pickle.dumps({"x": _Payload()}, protocol=2))
    with pytest.raises(ModelError, match="posix.system|os.system"):
        build_anny.read_pth(evil, "evil.pth")
    assert not os.path.exists(marker)

    # a well-formed tensor archive decodes to numpy without torch
    ok = build_anny.read_pth(_real_pth_bytes(), "coco.pth")
    assert isinstance(ok["nose"], np.ndarray) and ok["nose"].dtype == np.float32
    assert abs(float(ok["nose"].sum()) - 1.0) < 1e-3


def _real_pth_bytes():
    wheel = os.path.expanduser("~/.cache/charphoto/wheels/anny-0.6.2-py3-none-any.whl")
    if os.path.exists(wheel):
        with zipfile.ZipFile(wheel) as zw:
            return zw.read("anny/data/keypoints/coco.pth")
    anny = pytest.importorskip("anny")
    return open(os.path.join(os.path.dirname(anny.__file__), "data", "keypoints", "coco.pth"), "rb").read()


def test_model_loads_and_is_sane(ours):
    assert ours.n_shape == 6 and ours.joint_names[0] == "root" and len(ours.joint_names) == 104
    v, j = ours.shaped(ours.zero_shape())
    height = v[:, 1].max() - v[:, 1].min()
    assert 1.5 < height < 1.9                                   # metres, Y up
    nose = ours.keypoints(v)[0]
    assert nose[2] > j[0, 2]                                    # the face looks towards +Z
    assert json.loads(json.dumps(ours.phenotype_vector(age=0.2).tolist()))[1] == 0.2

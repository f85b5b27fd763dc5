"""Coarse-to-fine surface extraction against an analytic capsule body (ONNX stand-in with a numpy twin)."""

import numpy as np
import pytest

from character_from_photo.errors import ModelError
from character_from_photo.inference.learned import registry as registry
from character_from_photo.inference.learned import isosurface as surface

pytest.importorskip("onnx")
import learned_standins as S  # noqa: E402  (tests/fixtures)

RES = 128
VOXEL = 2.0 / RES


@pytest.fixture(scope="module")
def body():
    return S.slim_body()


@pytest.fixture(scope="module")
def occupancy(body, tmp_path_factory):
    path = S.capsule_query_model(body, tmp_path_factory.mktemp("caps") / "pifu_geometry_query.onnx")
    sess = registry.open_model("pifu_geometry_query", path=path)
    feats = np.zeros((1, 256, 128, 128), np.float32)

    def occ(points):
        out = np.empty(len(points), np.float32)
        for s in range(0, len(points), 65536):
            part = np.ascontiguousarray(points[s:s + 65536].T[None])
            out[s:s + part.shape[2]] = registry.run_checked(sess, {"features": feats, "points": part}, "caps")["occupancy"][0, 0]
        return out

    return occ


@pytest.fixture(scope="module")
def dense(occupancy):
    return surface.extract_surface(occupancy, RES, dense=True)


@pytest.fixture(scope="module")
def coarse(occupancy):
    return surface.extract_surface(occupancy, RES, start=32)


def test_standin_graph_matches_its_numpy_twin(body, occupancy):
    pts = np.random.default_rng(1).uniform(-1, 1, (20000, 3)).astype(np.float32)
    assert np.abs(occupancy(pts) - body.occupancy(pts)).max() < 1e-5


def test_coarse_to_fine_equals_dense_grid(dense, coarse):
    assert coarse.stats["points_evaluated"] < 0.1 * dense.stats["points_evaluated"]
    assert coarse.faces.shape == dense.faces.shape
    assert np.array_equal(coarse.faces, dense.faces)
    assert np.array_equal(coarse.vertices, dense.vertices)


def _surface_samples(body, n, seed):
    """Points on the union's boundary: random points pushed radially onto their closest capsule, kept
    where no other capsule covers them."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-0.9, 0.9, (n, 3))
    best, c_best = np.full(n, -np.inf), np.zeros((n, 3))
    r_best = np.zeros(n)
    for a, b, r in zip(body.a, body.b, body.r):
        d = b - a
        t = np.clip(((p - a) @ d) / max(d @ d, 1e-12), 0, 1)
        c = a + t[:, None] * d
        val = r - np.linalg.norm(p - c, axis=1)
        take = val > best
        best[take], c_best[take], r_best[take] = val[take], c[take], r
    u = p - c_best
    q = c_best + r_best[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)
    return q[np.abs(body.sdf(q)) < 1e-9]


def test_surface_within_one_voxel_of_the_analytic_surface(body, coarse):
    from scipy.spatial import cKDTree

    assert np.abs(body.sdf(coarse.vertices)).max() < VOXEL  # every vertex near the true surface
    q = _surface_samples(body, 20000, 2)
    assert len(q) > 5000
    dist, _ = cKDTree(coarse.vertices).query(q)
    assert dist.max() < VOXEL  # and the true surface is covered everywhere


def test_enclosed_volume_and_outward_winding(body, coarse):
    lo = np.minimum(body.a, body.b).min(0) - body.r.max()
    hi = np.maximum(body.a, body.b).max(0) + body.r.max()
    rng = np.random.default_rng(3)
    n_side = 120  # stratified (jittered) Monte Carlo over the bounding box: 1.7 M samples
    g = (np.stack(np.meshgrid(*(np.arange(n_side),) * 3, indexing="ij"), -1).reshape(-1, 3)
         + rng.uniform(0, 1, (n_side ** 3, 3))) / n_side
    pts = lo + g * (hi - lo)
    inside = np.concatenate([body.sdf(pts[s:s + 400000]) > 0 for s in range(0, len(pts), 400000)])
    truth = inside.mean() * np.prod(hi - lo)
    vol = surface.signed_volume(coarse.vertices, coarse.faces)
    assert vol > 0  # outward winding
    assert abs(vol - truth) / truth < 0.02
    # face normals point along the field's outward direction (towards lower sdf)
    v = coarse.vertices.astype(np.float64)
    f = coarse.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    centre = v[f].mean(1)
    outward = body.sdf(centre - 0.5 * VOXEL * n) > body.sdf(centre + 0.5 * VOXEL * n)
    assert outward.mean() > 0.99


def test_small_disconnected_pieces_are_removed(body):
    n = 65
    idx = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pts = surface.lattice_points(idx, n - 1)
    speck = 1.0 / (1.0 + np.exp(-60 * (0.05 - np.linalg.norm(pts - (0.8, 0.8, 0.8), axis=1))))
    vals = np.maximum(body.occupancy(pts), speck).astype(np.float32).reshape(n, n, n)
    verts, faces = surface.mesh_from_values(vals)
    assert np.linalg.norm(verts - (0.8, 0.8, 0.8), axis=1).min() > 0.3
    verts_all, faces_all = surface.mesh_from_values(vals, min_piece_fraction=0.0)
    assert np.linalg.norm(verts_all - (0.8, 0.8, 0.8), axis=1).min() < 0.1


def test_empty_and_nan_occupancy_are_clear_errors(body, tmp_path):
    with pytest.raises(ModelError, match="no surface"):
        surface.extract_surface(lambda p: np.zeros(len(p), np.float32), 64)
    with pytest.raises(ModelError, match="NaN"):
        surface.extract_surface(lambda p: np.full(len(p), np.nan, np.float32), 64)

"""Weight transfer: exact closest points (trimesh oracle), sums/influences, and the far (skirt) rule."""

import numpy as np
import pytest
import trimesh

from character_from_photo.rigging.body import skinning, smpl
from character_from_photo.rigging import weights
from character_from_photo.geometry.rotations import rodrigues

import synthetic_smpl

L_LEG, R_LEG = {1, 4, 7, 10}, {2, 5, 8, 11}


@pytest.fixture(scope="module")
def model(repo_root):
    return smpl.SMPLModel.load(synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")[0])


@pytest.fixture(scope="module")
def posed(model):
    rng = np.random.default_rng(3)
    aa = rng.normal(0, 0.25, (24, 3))
    aa[1] = [0, 0, 0.35]   # legs apart
    aa[2] = [0, 0, -0.35]
    return model.forward(rng.normal(0, 1, 10), rodrigues(aa), [0.1, 0.2, -0.3])


def skirt(center, radius=0.24, y0=-0.2, y1=-0.5, around=96, rows=8):
    """An open tube (a skirt) around both legs: (verts, faces)."""
    a = np.linspace(0, 2 * np.pi, around, endpoint=False)
    ys = np.linspace(y0, y1, rows)
    v = np.array([[center[0] + radius * np.cos(t), center[1] + y, center[2] + radius * np.sin(t)] for y in ys for t in a])
    f = []
    for r in range(rows - 1):
        for i in range(around):
            p, q = r * around + i, r * around + (i + 1) % around
            f += [[p, q, p + around], [q, q + around, p + around]]
    return v, np.array(f)


def _seg(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("...i,...i", p - a, ab) / np.maximum(np.einsum("...i,...i", ab, ab), 1e-30), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def brute_force_distance(q, tri):
    """Independent oracle: distance to every triangle = in-plane projection if inside, else nearest edge."""
    out = []
    for p in q:
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        h = np.einsum("fi,fi->f", p - a, n)
        proj = p - h[:, None] * n
        inside = np.ones(len(tri), bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= np.einsum("fi,fi->f", np.cross(v - u, proj - u), n) >= 0
        edge = np.minimum(np.minimum(_seg(p, a, b), _seg(p, b, c)), _seg(p, c, a))
        out.append(np.min(np.where(inside, np.abs(h), edge)))
    return np.array(out)


def test_closest_points_match_brute_force(model, posed):
    rng = np.random.default_rng(0)
    q = posed.verts[rng.choice(6890, 300)] + rng.normal(0, 0.04, (300, 3))
    ours = weights.closest_points(posed.verts, model.faces, q)
    dist = brute_force_distance(q, posed.verts[model.faces])
    assert np.all(ours.distance >= dist - 1e-9)          # a real surface point: never closer than the truth
    assert np.quantile(ours.distance - dist, 0.99) < 1e-9  # and the closest one (k candidates)
    assert np.max(ours.distance - dist) < 1e-2
    # barycentrics reproduce the point
    tri = posed.verts[model.faces[ours.face]]
    np.testing.assert_allclose(np.einsum("nk,nkc->nc", ours.bary, tri), ours.point, atol=1e-12)
    assert ours.bary.min() >= -1e-12


def test_transfer_at_body_vertices_reproduces_body_weights(model, posed):
    got = weights.transfer_weights(posed.verts, model.faces, model.weights, model.parents, posed.verts,
                                   model.faces, iterations=0, near=10, far=11)
    # expected, computed here rather than by weights.prune: the 4 largest body weights, renormalised
    top = np.argsort(-model.weights, axis=1)[:, :4]
    expect = np.zeros_like(model.weights)
    rows = np.arange(len(top))[:, None]
    expect[rows, top] = model.weights[rows, top]
    expect /= expect.sum(axis=1, keepdims=True)
    srt = -np.sort(-model.weights, axis=1)
    # rows whose 4th and 5th (non-zero) weights tie may keep either of them
    clear = ~((srt[:, 3] - srt[:, 4] <= 1e-6) & (srt[:, 4] > 1e-9))
    assert clear.mean() > 0.99
    np.testing.assert_allclose(weights.to_dense(got.indices, got.weights, 24)[clear], expect[clear], atol=1e-6)


def test_weights_are_normalised_and_sparse(model, posed):
    mesh = trimesh.Trimesh(posed.verts, model.faces, process=False).subdivide()
    v = mesh.vertices + 0.01 * mesh.vertex_normals
    got = weights.transfer_weights(posed.verts, model.faces, model.weights, model.parents, v, mesh.faces)
    assert got.indices.shape == (len(v), 4) and got.weights.dtype == np.float32 and got.indices.dtype == np.int32
    np.testing.assert_allclose(got.weights.sum(axis=1), 1.0, atol=1e-6)
    assert got.weights.min() >= 0 and got.indices.min() >= 0 and got.indices.max() < 24
    assert (got.weights[:, 0] >= got.weights[:, -1]).all()


def _split(skin, mask):
    infl = [{int(j) for j, w in zip(i, ws) if w > 1e-4} for i, ws in zip(skin.indices[mask], skin.weights[mask])]
    return sum(1 for s in infl if s & L_LEG and s & R_LEG)


def test_far_skirt_stays_on_one_chain(model):
    rest = model.forward(model.zero_shape(), np.tile(np.eye(3), (24, 1, 1)))
    pelvis = rest.joints[0]
    v, f = skirt(pelvis)
    naive = weights.transfer_weights(rest.verts, model.faces, model.weights, model.parents, v, f, near=10, far=11)
    ruled = weights.transfer_weights(rest.verts, model.faces, model.weights, model.parents, v, f)
    far = ruled.far_factor >= 1
    assert far.sum() > 100
    assert _split(naive, far) > 20          # the plain transfer does tear the hem between the legs
    assert _split(ruled, far) == 0          # the rule does not
    anc, _, _ = weights.tree_tables(model.parents)
    for i, ws in zip(ruled.indices[far], ruled.weights[far]):   # every far vertex: influences on one chain
        js = [int(j) for j, w in zip(i, ws) if w > 1e-6]
        assert all(anc[a, b] or anc[b, a] for a in js for b in js)
    # the hem's front and back (between the legs) move mostly with the pelvis
    dense = weights.to_dense(ruled.indices, ruled.weights, 24)
    mid = far & (np.abs(v[:, 0] - pelvis[0]) < 0.012)
    assert mid.sum() >= 4 and np.all(dense[mid, 0] > 0.5)
    # and the weights vary smoothly along the hem (no flip from one leg to the other between neighbours)
    e = np.concatenate([f[:, :2], f[:, 1:], f[:, ::2]])
    e = e[far[e[:, 0]] & far[e[:, 1]]]
    assert np.abs(dense[e[:, 0]] - dense[e[:, 1]]).sum(axis=1).max() < 1.0  # a flip would be ≥ 1
    np.testing.assert_allclose(ruled.weights.sum(axis=1), 1.0, atol=1e-6)

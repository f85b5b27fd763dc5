"""Decimation, UV atlas and baking against analytic answers (no bpy).

Oracles: an analytic colour field and analytic skin-weight field evaluated at the points themselves, an
analytic signed distance for the decimated shape, skimage's polygon rasteriser for texel coverage, and chart
adjacency recomputed here from the per-corner UVs (not from ``uv_atlas``'s own chart labels).
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from character_from_photo.geometry import image as image_ops
from character_from_photo.texturing import bake, decimate, uv_atlas

SIZE = 1024
GUTTER = 4


def color_field(p):
    """A smooth sRGB colour in [0.05, 0.95] for points p (N, 3) on a unit-ish shape."""
    return np.stack([0.5 + 0.45 * np.sin(2.1 * p[:, 0] + 0.3),
                     0.5 + 0.45 * np.cos(1.7 * p[:, 1] - 0.2),
                     0.5 + 0.45 * np.sin(1.9 * p[:, 2] + 1.1 * p[:, 0])], axis=1)


@pytest.fixture(scope="session")
def sphere():
    trimesh = pytest.importorskip("trimesh")
    m = trimesh.creation.icosphere(subdivisions=5)  # 20 480 faces
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="session")
def baked(sphere):
    v, f = sphere
    atlas = uv_atlas.build_atlas(v, f, texture_size=SIZE, gutter_px=GUTTER)
    col = color_field(v).astype(np.float32)
    res = bake.bake_vertex_colors(atlas.loop_uvs, f, col, size=SIZE)
    return atlas, col, res


def _corner_errors(image, loop_uvs, faces, col):
    uv = loop_uvs.reshape(-1, 2)
    got = image_ops.sample_image(image[:, :, :3], uv)
    want = col[faces.reshape(-1)] * 255.0
    return np.abs(got - want).max(axis=1)


def test_atlas_shape_and_range(sphere, baked):
    v, f = sphere
    atlas, _, _ = baked
    assert atlas.loop_uvs.shape == (len(f), 3, 2) and atlas.loop_uvs.dtype == np.float32
    assert atlas.loop_uvs.min() >= 0.0 and atlas.loop_uvs.max() <= 1.0
    assert atlas.chart_count > 1 and 0.2 < atlas.utilization <= 1.0
    # no UV triangle collapses and none folds over inside its chart (xatlas may mirror whole charts,
    # which is harmless for colour textures)
    e1 = atlas.loop_uvs[:, 1] - atlas.loop_uvs[:, 0]
    e2 = atlas.loop_uvs[:, 2] - atlas.loop_uvs[:, 0]
    a = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert np.all(a != 0)
    chart = _charts_from_uvs(atlas.loop_uvs, f)
    pos = np.bincount(chart, weights=(a > 0).astype(float)) / np.bincount(chart)
    assert np.all((pos == 0) | (pos == 1)), "a chart has folded-over triangles"


def test_baked_colour_at_vertex_uvs(sphere, baked):
    v, f = sphere
    atlas, col, res = baked
    err = _corner_errors(res.image, atlas.loop_uvs, f, col)
    assert np.median(err) <= 2.0, np.median(err)
    assert np.percentile(err, 99) <= 8.0, np.percentile(err, 99)


def test_texels_inside_triangles_are_filled(baked):
    from skimage.draw import polygon

    atlas, _, res = baked
    assert np.all(res.image[:, :, 3] == 255)
    # skimage's own scan conversion of every UV triangle (texel centres at integer + 0.5 in pixel units)
    oracle = np.zeros((SIZE, SIZE), dtype=bool)
    px = atlas.loop_uvs[:, :, 0] * SIZE - 0.5
    py = (1.0 - atlas.loop_uvs[:, :, 1]) * SIZE - 0.5
    for x, y in zip(px, py):
        rr, cc = polygon(y, x, shape=oracle.shape)
        oracle[rr, cc] = True
    missing = oracle & ~res.coverage
    assert missing.sum() == 0, f"{missing.sum()} texels inside UV triangles were not rasterised"
    # and nothing far outside the triangles is claimed as covered
    assert (res.coverage & ~oracle).sum() <= 0.01 * oracle.sum()


def _charts_from_uvs(loop_uvs, faces):
    """Charts recomputed from the UVs: two faces sharing a mesh edge with equal UVs at both ends are joined."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nf = len(faces)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    euv = np.concatenate([loop_uvs[:, [0, 1]], loop_uvs[:, [1, 2]], loop_uvs[:, [2, 0]]])  # (3F, 2, 2)
    fid = np.tile(np.arange(nf), 3)
    swap = e[:, 0] > e[:, 1]
    e = np.where(swap[:, None], e[:, ::-1], e)
    euv = np.where(swap[:, None, None], euv[:, ::-1], euv)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, euv, fid = e[order], euv[order], fid[order]
    same = np.all(e[1:] == e[:-1], axis=1) & np.all(np.abs(euv[1:] - euv[:-1]) < 1e-6, axis=(1, 2))
    a, b = fid[:-1][same], fid[1:][same]
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(nf, nf))
    return connected_components(g, directed=False)[1]


def test_gutter_is_at_least_4px(sphere, baked):
    v, f = sphere
    atlas, col, res = baked
    chart = _charts_from_uvs(atlas.loop_uvs, f)
    label = np.full(res.coverage.shape, -1)
    label[res.coverage] = chart[res.face_map[res.coverage]]
    # covered texels on a chart's rim
    pad = np.pad(res.coverage, 1)
    rim = res.coverage & ~(pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:])
    r, c = np.nonzero(rim)
    pairs = cKDTree(np.stack([r, c], 1)).query_pairs(2 * GUTTER, output_type="ndarray")
    la, lb = label[r[pairs[:, 0]], c[pairs[:, 0]]], label[r[pairs[:, 1]], c[pairs[:, 1]]]
    assert np.all(la == lb), "two charts come closer than two gutters: their gutters would overlap"
    # so every texel within GUTTER px of a chart took that chart's colour; and the mip-mapped texture
    # (4x4 box, mip level 2) still reads each vertex's colour closely -- while an unfilled one does not
    def mip2(img):
        return img.reshape(SIZE // 4, 4, SIZE // 4, 4, -1).mean(axis=(1, 3))

    filled = _corner_errors(mip2(res.image.astype(np.float64)), atlas.loop_uvs, f, col)
    black = res.image.astype(np.float64) * res.coverage[:, :, None]
    unfilled = _corner_errors(mip2(black), atlas.loop_uvs, f, col)
    assert np.percentile(filled, 99) <= 12.0, np.percentile(filled, 99)
    assert np.percentile(unfilled, 99) > 2 * np.percentile(filled, 99)


def test_v_orientation_row0_is_top():
    # one triangle in the top-left corner of UV space (v near 1) must land in the first image rows
    uv = np.array([[[0.0, 1.0], [0.25, 1.0], [0.0, 0.75]]], dtype=np.float32)
    res = bake.bake_vertex_colors(uv, np.array([[0, 1, 2]]), np.ones((3, 3), np.float32), size=64)
    r, c = np.nonzero(res.coverage)
    assert r.max() < 16 and c.max() < 16 and r.min() == 0 and c.min() == 0


def test_interpolation_is_linear_light():
    # halfway between black and white: linear 0.5 -> sRGB byte 188 (sRGB interpolation would give 128)
    uv = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]], np.float32)
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    cols = np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0], [1, 1, 1]], np.float32)  # u = 0 black, u = 1 white
    res = bake.bake_vertex_colors(uv, faces, cols, size=64)
    mid = res.image[:, 31:33, 0].astype(float).mean()
    lin_half = 1.055 * 0.5 ** (1 / 2.4) - 0.055
    assert abs(mid - 255 * lin_half) < 3.0, mid


def test_sampler_bake_matches_field(sphere, baked):
    v, f = sphere
    atlas, col, _ = baked
    calls = []

    def sampler(pos, nrm, face):
        calls.append(len(pos))
        assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
        assert np.allclose(nrm, pos / np.linalg.norm(pos, axis=1, keepdims=True), atol=0.02)  # unit sphere
        assert np.allclose(np.linalg.norm(pos, axis=1), 1.0, atol=0.01)
        return color_field(pos / np.linalg.norm(pos, axis=1, keepdims=True))

    progress = []
    res = bake.bake_sampler(atlas.loop_uvs, f, v, sampler, size=SIZE, chunk=100_000,
                            progress=lambda x, s: progress.append(x))
    assert max(calls) <= 100_000 and sum(calls) == res.coverage.sum()
    assert progress and progress[-1] == 1.0 and np.all(np.diff(progress) >= 0)
    err = _corner_errors(res.image, atlas.loop_uvs, f, col)
    assert np.median(err) <= 2.0 and np.percentile(err, 99) <= 8.0


# --------------------------------------------------------------------------------------- decimation


def _capsule_sdf(p):
    """Signed distance of a union of capsules (a stick figure), metres-ish units."""
    caps = [((0, 0.55, 0), (0, 0.75, 0), 0.1), ((0, -0.05, 0), (0, 0.45, 0), 0.16),
            ((-0.1, -0.1, 0), (-0.12, -0.9, 0.02), 0.07), ((0.1, -0.1, 0), (0.12, -0.9, 0.02), 0.07),
            ((-0.18, 0.4, 0), (-0.45, 0.0, 0.05), 0.05), ((0.18, 0.4, 0), (0.45, 0.0, 0.05), 0.05)]
    d = []
    for a, b, r in caps:
        a, b = np.asarray(a, float), np.asarray(b, float)
        t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        d.append(np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1) - r)
    return np.min(d, axis=0)


JOINTS = np.array([[0, 0.65, 0], [0, 0.2, 0], [-0.11, -0.5, 0], [0.11, -0.5, 0], [-0.3, 0.2, 0], [0.3, 0.2, 0.0]])


def _weight_field(p):
    """Smooth dense weights over 6 joints (softmax of negative squared distance), (N, 6)."""
    d2 = ((p[:, None, :] - JOINTS[None]) ** 2).sum(-1)
    w = np.exp(-(d2 - d2.min(axis=1, keepdims=True)) / 0.02)
    return w / w.sum(axis=1, keepdims=True)


def _sparse4(w):
    idx = np.argsort(-w, axis=1)[:, :4]
    ww = np.take_along_axis(w, idx, axis=1)
    return idx.astype(np.int32), (ww / ww.sum(axis=1, keepdims=True)).astype(np.float32)


@pytest.fixture(scope="session")
def figure():
    from skimage.measure import marching_cubes

    n = 120
    g = np.linspace(-1, 1, n)
    P = np.stack(np.meshgrid(g * 0.55, g, g * 0.25, indexing="ij"), -1)
    spacing = (g[1] - g[0]) * np.array([0.55, 1.0, 0.25])
    vol = _capsule_sdf(P.reshape(-1, 3)).reshape(P.shape[:3])
    verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=tuple(spacing))
    verts = verts + np.array([-0.55, -1.0, -0.25])
    return verts, faces.astype(np.int64)


def test_decimation_keeps_silhouette_and_weights(figure):
    trimesh = pytest.importorskip("trimesh")
    v, f = figure
    assert len(f) > 60_000
    si, sw = _sparse4(_weight_field(v))
    col = color_field(v).astype(np.float32)
    prog = []
    d = decimate.decimate(v, f, target_faces=20_000, skin_indices=si, skin_weights=sw, vertex_colors=col,
                          progress=lambda x, s: prog.append(x))
    assert prog[-1] == 1.0
    assert abs(len(d.faces) - 20_000) <= 200 and d.faces.dtype == np.int32
    assert d.faces.max() == len(d.verts) - 1
    # silhouette: the new vertices stay on the analytic surface, and the new surface reaches every part of
    # the original (symmetric Hausdorff distance by dense surface samples)
    mc_err = np.abs(_capsule_sdf(v)).max()  # what marching cubes itself is off by
    assert np.abs(_capsule_sdf(d.verts)).max() <= mc_err + 0.004
    old = trimesh.Trimesh(v, f, process=False)
    new = trimesh.Trimesh(d.verts, d.faces, process=False)
    so, _ = trimesh.sample.sample_surface(old, 150_000, seed=1)
    sn, _ = trimesh.sample.sample_surface(new, 150_000, seed=2)
    haus = max(cKDTree(sn).query(so)[0].max(), cKDTree(so).query(sn)[0].max())
    diag = np.linalg.norm(v.max(0) - v.min(0))
    assert haus < 0.01 * diag, (haus, diag)
    # weights: rows sum to 1, at most 4 influences, and they match the analytic field at the new positions
    assert d.skin_indices.shape == (len(d.verts), 4) and d.skin_weights.dtype == np.float32
    assert np.allclose(d.skin_weights.sum(axis=1), 1.0, atol=1e-5)
    assert np.all(d.skin_weights >= 0) and np.all((d.skin_weights > 0).sum(axis=1) <= 4)
    dense = np.zeros((len(d.verts), len(JOINTS)))
    np.add.at(dense, (np.arange(len(d.verts))[:, None], d.skin_indices), d.skin_weights)
    _, want = _sparse4(_weight_field(d.verts))
    want_dense = np.zeros_like(dense)
    np.put_along_axis(want_dense, _sparse4(_weight_field(d.verts))[0], want, axis=1)
    err = np.abs(dense - want_dense).max(axis=1)
    assert np.median(err) < 0.02 and np.percentile(err, 99) < 0.1, (np.median(err), np.percentile(err, 99))
    # colours carried along
    cerr = np.abs(d.vertex_colors - color_field(d.verts)).max(axis=1) * 255
    assert np.median(cerr) <= 1.0 and np.percentile(cerr, 99) <= 4.0


def test_decimation_noop_below_target(sphere):
    v, f = sphere
    d = decimate.decimate(v, f, target_faces=len(f) + 10)
    assert np.array_equal(d.faces, f) and np.array_equal(d.verts, v)


def test_sparse_weight_blend_merges_duplicates():
    ci = np.array([[[1, 2, 0, 0], [2, 3, 0, 0], [2, 5, 6, 0]]])
    cw = np.array([[[0.5, 0.5, 0, 0], [0.9, 0.1, 0, 0], [0.4, 0.3, 0.3, 0]]], np.float32)
    i, w = decimate.blend_sparse_weights(ci, cw, np.array([[0.2, 0.3, 0.5]]))
    dense = np.zeros(8)
    np.add.at(dense, i[0], w[0])
    # joint 2: 0.1 + 0.27 + 0.2 = 0.57 (largest), then 5 and 6 (0.15 each) then 1 (0.1); 3 (0.03) is pruned
    assert i[0, 0] == 2 and set(i[0, 1:3]) == {5, 6} and i[0, 3] == 1
    full = np.array([0, 0.1, 0.57, 0, 0, 0.15, 0.15, 0])
    assert np.allclose(dense, full / full.sum(), atol=1e-6)


def test_decimate_character_record(figure):
    from character_from_photo.rigging.character import Character

    v, f = figure
    si, sw = _sparse4(_weight_field(v))
    ch = Character(name="fig", rest_verts=v, faces=f.astype(np.int32), joint_names=[f"j{i}" for i in range(6)],
                   parents=np.array([-1, 0, 1, 1, 0, 0]), rest_joints=JOINTS.copy(), skin_indices=si,
                   skin_weights=sw, vertex_colors=color_field(v).astype(np.float32),
                   loop_uvs=np.zeros((len(f), 3, 2), np.float32), metadata={"source": "test"})
    out = decimate.decimate_character(ch, target_faces=10_000).validate()
    assert abs(len(out.faces) - 10_000) <= 100 and out.loop_uvs is None and out.texture is None
    assert out.vertex_colors.shape == (len(out.rest_verts), 3) and out.metadata["source"] == "test"
    assert out.metadata["decimation"]["source_faces"] == len(f)
    # judged independently of decimate's own number: against the analytic surface the figure was meshed from,
    # and the reported distance against one measured here (vertices to dense samples of the original)
    from surface_distance import distance_to_surface

    mc_err = np.abs(_capsule_sdf(v)).max()
    analytic = np.abs(_capsule_sdf(out.rest_verts)).max()
    measured = distance_to_surface(out.rest_verts, v, f, n=6).max()
    reported = out.metadata["decimation"]["max_surface_distance"]
    print(f"decimated vertices: {1000 * analytic:.2f} mm off the analytic surface (marching cubes {1000 * mc_err:.2f} mm), "
          f"{1000 * measured:.2f} mm from the original mesh; decimate reports {1000 * reported:.2f} mm")
    assert analytic <= mc_err + 0.004
    assert abs(reported - measured) <= 0.25 * measured + 0.0005


def test_texture_character_pipeline(figure):
    from character_from_photo.rigging.character import Character
    from character_from_photo.texturing.character import texture_character

    v, f = figure
    si, sw = _sparse4(_weight_field(v))
    ch = Character(name="fig", rest_verts=v, faces=f.astype(np.int32), joint_names=[f"j{i}" for i in range(6)],
                   parents=np.array([-1, 0, 1, 1, 0, 0]), rest_joints=JOINTS.copy(), skin_indices=si,
                   skin_weights=sw, vertex_colors=color_field(v).astype(np.float32))
    prog = []
    out = texture_character(ch, texture_size=512, target_faces=8000, progress=lambda x, s: prog.append(x))
    out.validate()
    assert out.texture.shape == (512, 512, 4) and out.texture.dtype == np.uint8
    assert prog[-1] == 1.0 and np.all(np.diff(prog) >= -1e-12)
    err = _corner_errors(out.texture, out.loop_uvs, out.faces.astype(np.int64), color_field(out.rest_verts))
    assert np.median(err) <= 2.0 and np.percentile(err, 99) <= 8.0

"""Built-in path, clothed surface (inference/builtin/surface.py) on a synthetic loose garment: the true body's
silhouette dilated (a coat) is the mask. The oracles are the mask itself (IoU measured with skimage's polygon fill,
not the module's raster) and the geometry of the body (which way is front/back)."""

import numpy as np
from scipy.ndimage import binary_dilation

from character_from_photo.geometry import raster
from character_from_photo.geometry.camera import default_camera, project
from character_from_photo.inference.builtin.path import rigid_features
from character_from_photo.inference.builtin.surface import shape_surface, vertex_normals
from character_from_photo.rigging.body.anny import load_anny


def _polygon_silhouette(verts, faces, camera, H, W):
    from skimage.draw import polygon

    uv, _ = project(verts, camera)
    sil = np.zeros((H, W), bool)
    for t in uv[faces] - 0.5:
        rr, cc = polygon(t[:, 1], t[:, 0], shape=(H, W))
        sil[rr, cc] = True
    return sil


def test_surface_grows_into_a_loose_garment_with_depth():
    model = load_anny()
    W, H = 512, 640
    cam = default_camera(W, H)
    rest = np.tile(np.eye(3), (model.n_joints, 1, 1))
    body = model.forward(model.zero_shape(), rest, np.array([0, 0.05, -2.4])).verts
    faces = model.faces
    sil = _polygon_silhouette(body, faces, cam, H, W)
    # a coat: 10 px wider all round, the arm gaps bridged near the torso
    coat = binary_dilation(sil, iterations=10)
    surf = shape_surface(body, faces, coat, cam, rigid=rigid_features(model))
    new = _polygon_silhouette(surf.verts, faces, cam, H, W)
    before, after = raster.iou(sil, coat), raster.iou(new, coat)
    assert after >= 0.93 and after > before + 0.08, (before, after)
    # front and back both move with the garment (no flat extrusion): on the torso, vertices facing the camera come
    # towards it, those facing away go back, each by a fraction of the rim's sideways growth
    N = vertex_normals(body, faces)
    view = -body / np.linalg.norm(body, axis=1, keepdims=True)
    cosv = np.einsum("vc,vc->v", N, view)
    names = np.array([n.split(".")[0] for n in model.joint_names])
    torso = np.char.startswith(names[model.weights.argmax(1)].astype(str), "spine")
    d = surf.verts - body
    towards = np.einsum("vc,vc->v", d, view)
    rim = torso & (np.abs(cosv) < 0.2)
    growth = np.linalg.norm(d[rim][:, :2], axis=1).mean()
    front, back = towards[torso & (cosv > 0.7)].mean(), towards[torso & (cosv < -0.7)].mean()
    assert growth > 0.015
    assert front > 0.25 * growth and back < -0.25 * growth, (growth, front, back)
    # no spikes, no folds
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    stretch = np.linalg.norm(surf.verts[e[:, 0]] - surf.verts[e[:, 1]], axis=1) / np.linalg.norm(
        body[e[:, 0]] - body[e[:, 1]], axis=1)
    assert np.percentile(stretch, 99) < 3.0

    def fn(v):
        n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
    assert (np.einsum("fc,fc->f", fn(body), fn(surf.verts)) < 0).mean() < 0.01


def test_surface_shrinks_where_the_body_sticks_out():
    model = load_anny()
    W, H = 512, 640
    cam = default_camera(W, H)
    body = model.forward(model.phenotype_vector(weight=0.9), np.tile(np.eye(3), (model.n_joints, 1, 1)),
                         np.array([0, 0.05, -2.4])).verts
    thin = model.forward(model.phenotype_vector(weight=0.1), np.tile(np.eye(3), (model.n_joints, 1, 1)),
                         np.array([0, 0.05, -2.4])).verts
    mask = _polygon_silhouette(thin, model.faces, cam, H, W)
    surf = shape_surface(body, model.faces, mask, cam, rigid=rigid_features(model))
    before = raster.iou(_polygon_silhouette(body, model.faces, cam, H, W), mask)
    after = raster.iou(_polygon_silhouette(surf.verts, model.faces, cam, H, W), mask)
    assert after > before + 0.03 and after > 0.9, (before, after)

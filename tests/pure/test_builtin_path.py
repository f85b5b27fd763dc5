"""Built-in path end to end on the rendered-photo fixture (inference/builtin/path.py, builtin_surface.py,
builtin_texture.py): photo → person stage → Anny fit → clothed surface → colours → bake → Character.

Oracles are the fixture's ground truth (Blender render: photo, mask; the true posed mesh and camera) and
computations independent of the code under test: silhouettes filled triangle by triangle with skimage's polygon
scan-converter (no z-buffer, no shared raster code), point-to-surface distances with the rigging core's exact
closest-point search, and a similarity alignment written here (Umeyama) for the one unobservable monocular scale.
"""

import numpy as np
import pytest

from character_from_photo.geometry import raster
from character_from_photo.geometry.camera import project
from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import load_photo
from builtin_eval import (aligned_chamfer, gt_in_camera_frame, heldout_psnr, polygon_silhouette,
                          reconstruction_in_body_frame, render_vertex_colours)

TIGHT = ("a_pose_average", "arms_raised_heavy")   # outfits without loose garments
PATTERNED = ("a_pose_average", "walking_slim_skirt", "arms_raised_heavy")   # striped and checked all over


@pytest.fixture(scope="module")
def recs(rendered_photos):
    out = []
    for item in rendered_photos:
        photo = load_photo(item["photo"])
        person = detect_person(photo)
        out.append((item, photo, person, reconstruct_builtin(photo, person)))
    return out


def render_colours(verts, faces, colour_fn, camera, H, W):
    """Camera-frame mesh coloured per pixel by ``colour_fn(pos, nrm, face_vertices, bary)``, rasterised by
    builtin_eval's independent z-buffer (not raster.rasterize)."""
    from builtin_eval import zbuffer_raster
    from character_from_photo.inference.builtin.surface import vertex_normals

    uv, z = project(verts, camera)
    fid, bary = zbuffer_raster(uv, z, faces, H, W)
    cov = fid >= 0
    N = vertex_normals(verts, faces)
    f = faces[fid[cov]]
    b = bary[cov]
    pos = np.einsum("nk,nkc->nc", b, verts[f])
    nrm = np.einsum("nk,nkc->nc", b, N[f])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    img = np.zeros((H, W, 3))
    img[cov] = colour_fn(pos, nrm, f, b)
    return img, cov


def test_silhouette_iou_from_the_estimated_camera(recs):
    for item, photo, person, rec in recs:
        H, W = item["mask"].shape
        sil = polygon_silhouette(rec.verts, rec.faces, rec.camera, H, W)
        iou = raster.iou(sil, item["mask"])
        assert iou >= 0.93, f"{item['name']}: silhouette IoU {iou:.3f}"
        # the surface stage improved on the bare body, and the reported number is honest
        body = polygon_silhouette(rec.fit.verts, rec.fit.faces, rec.camera, H, W)
        assert iou > raster.iou(body, item["mask"]) + 0.02
        assert abs(rec.numbers["silhouette_iou"] - raster.iou(sil, person.mask)) < 0.02


def test_2d_joint_error(recs):
    for item, photo, person, rec in recs:
        kp, _ = project(rec.model.keypoints(rec.fit.verts), rec.camera)
        err = np.linalg.norm(kp - item["coco17"], axis=1).mean() / item["height_px"]
        assert err <= 0.02, f"{item['name']}: {100 * err:.2f}% of height"


def test_chamfer_to_ground_truth_for_tight_outfits(recs):
    for item, photo, person, rec in recs:
        if item["name"] not in TIGHT:
            continue
        nb = item["body_vertex_count"]
        gt = gt_in_camera_frame(item)[:nb]
        gt_faces = item["faces"][np.all(item["faces"] < nb, axis=1)]
        d = aligned_chamfer(rec.verts, rec.faces, gt, gt_faces)
        assert d <= 0.02, f"{item['name']}: Chamfer {100 * d:.2f} cm"


def test_surface_is_clean(recs):
    for item, photo, person, rec in recs:
        f = rec.faces[:len(rec.fit.faces)]              # the body's part; a garment's faces follow (test_builtin_garments)
        assert np.array_equal(f, rec.fit.faces)         # same closed, manifold topology as the Anny body
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        assert np.all(np.unique(edges, axis=0, return_counts=True)[1] == 2)
        assert np.all(np.isfinite(rec.verts))

        def normals(v):
            n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
            return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
        flipped = np.einsum("fc,fc->f", normals(rec.fit.verts), normals(rec.verts)) < 0
        assert flipped.mean() < 0.01, f"{item['name']}: {flipped.sum()} faces folded over"
        le = lambda v: np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)  # noqa: E731
        stretch = le(rec.verts[:rec.n_body]) / le(rec.fit.verts)
        assert np.percentile(stretch, 99) < 2.5 and stretch.max() < 15, f"{item['name']}: spiky surface"
        # depth: loose parts get a rounded, not flat, cross-section (front and back both moved)
        assert rec.numbers["max_displacement_m"] < 0.25


# Stricter than the front view (test_front_view_texture_psnr): texture AND 3D pose vs the truth from the
# TRUE camera (the photo's view and ±20° about the body's vertical), through builtin_eval's own z-buffered
# rasteriser, after carrying the reconstruction into the body frame by the similarity that maps its fitted body onto
# the true body (see builtin_eval.heldout_psnr). Any 3D pose error the photo cannot show (a limb's depth) moves the
# colours here. Measured (dB, views 0/-20/+20): a_pose_average 25.2/24.1/25.4, arms_raised_heavy 24.9/22.9/25.1,
# walking_slim_skirt 22.3/21.4/23.0 — by design about 1.5-2 dB below the plain projection's 27.8/26.1/26.9,
# 26.7/24.3/26.0, 23.0/21.3/23.8: the texture damps the studio light's specular highlights and its darkest shading
# (the truth here is the lit photo) and puts the photo's face on the head's own features. The skirt photo's limit is
# BlazePose's depth of the arms (its forearm and upper arm directions are 15-25° off; the fit follows them): with only
# the arms' true rotations put into the fit its photo view scored 25.8 dB, with the whole true pose 29.1 dB
# (plain projection). Thresholds: 24 / 22.5 dB for the tight outfits, 21.5 / 20.5 dB for the skirt. Control: the
# same colours moved 5 cm up the body score 20.9-21.2 dB from the front, 21.2-21.3 dB turned (tight outfits).
PSNR_MIN = {"tight": (24.0, 22.5), "loose": (21.5, 20.5)}
VIEWS = (0.0, -20.0, 20.0)


def _heldout(item, photo, rec, colours=None, views=VIEWS):
    nb = item["body_vertex_count"]
    A = reconstruction_in_body_frame(rec, item["verts"][:nb])
    c = item["camera"]
    return heldout_psnr(item["verts"], item["faces"], A, rec.faces, rec.vertex_colors if colours is None else colours,
                        photo.rgb.astype(np.float64), item["mask"], c["K"], c["R"], c["t"],
                        item["verts"][:nb].mean(0), views)


def test_texture_psnr_from_the_true_camera_and_turned_views(recs):
    for item, photo, person, rec in recs:
        front, *turned = _heldout(item, photo, rec)
        lo_front, lo_turned = PSNR_MIN["tight" if item["name"] in TIGHT else "loose"]
        print(f"{item['name']}: PSNR front {front:.1f}, turned {', '.join(f'{p:.1f}' for p in turned)} dB")
        assert front >= lo_front, f"{item['name']}: PSNR from the true camera {front:.1f} dB"
        assert min(turned) >= lo_turned, f"{item['name']}: PSNR from turned views {turned} dB"
        assert np.all(np.isfinite(rec.vertex_colors)) and rec.vertex_colors.min() >= 0 and rec.vertex_colors.max() <= 1


def test_texture_psnr_rejects_a_misplaced_texture(recs):
    """Control: the check can fail. The reconstruction's own colours, each taken from the vertex 5 cm higher up
    the (aligned) body, drop well below the thresholds from the photo's view and a turned one."""
    from scipy.spatial import cKDTree

    for item, photo, person, rec in recs:
        if item["name"] not in TIGHT:
            continue
        A = reconstruction_in_body_frame(rec, item["verts"][:item["body_vertex_count"]])
        moved = rec.vertex_colors[cKDTree(A).query(A + [0.0, 0.05, 0.0])[1]]
        front, turned = _heldout(item, photo, rec, moved, views=(0.0, 20.0))
        print(f"{item['name']}: control PSNR front {front:.1f}, turned {turned:.1f} dB")
        assert front < PSNR_MIN["tight"][0] - 1.5 and turned < PSNR_MIN["tight"][1] - 1.0


def _like_background(colours, photo, mask, tol):
    """Share of ``colours`` within ``tol`` (RGB distance) of some background colour of the photo (outside the
    true mask; the background is a vertical gradient, so a subsample of it covers every colour it has)."""
    from scipy.spatial import cKDTree

    bg = photo.rgb[~mask]
    d, _ = cKDTree(bg[:: max(1, len(bg) // 20000)]).query(colours)
    return float(np.mean(d < tol))


def test_front_texture_has_no_background_bleed(recs):
    for item, photo, person, rec in recs:
        A = reconstruction_in_body_frame(rec, item["verts"][:item["body_vertex_count"]])
        c = item["camera"]
        H, W = item["mask"].shape
        img, cov = render_vertex_colours(A @ np.asarray(c["R"]).T + np.asarray(c["t"]), rec.faces, rec.vertex_colors,
                                         c["K"], H, W)
        like_bg = _like_background(img[cov & item["mask"]], photo, item["mask"], 0.02)
        assert like_bg < 0.05, f"{item['name']}: {100 * like_bg:.1f}% of the front looks like the background"


def _turn(verts, centre, angle):
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (verts - centre) @ R.T + centre


def _check_back(item, photo, img, cov, what):
    """A render from behind covers most of the person's area, and almost none of it has the background's colour or
    the empty (black) colour."""
    assert cov.sum() > 0.5 * item["mask"].sum()
    like_bg = _like_background(img[cov], photo, item["mask"], 0.03)
    print(f"{item['name']}: {100 * like_bg:.2f}% of the {what} back looks like the background")
    assert like_bg < 0.05, f"{item['name']}: {100 * like_bg:.1f}% of the {what} back looks like the background"
    black = np.mean(np.all(img[cov] < 0.02, axis=1))
    assert black < 0.01, f"{item['name']}: {100 * black:.1f}% of the {what} back is black (uncoloured)"


def test_back_is_not_background(recs):
    for item, photo, person, rec in recs:
        H, W = item["mask"].shape
        back_verts = _turn(rec.verts, rec.fit.joints[0], np.pi)
        img, cov = render_colours(back_verts, rec.faces,
                                  lambda p, n, f, b: np.einsum("nk,nkc->nc", b, rec.vertex_colors[f]),
                                  rec.camera, H, W)
        _check_back(item, photo, img, cov, "per-vertex")


@pytest.fixture(scope="module")
def baked(recs):
    """Each reconstruction through the shared stages at the product's defaults (``pipeline.Options``): rig, un-pose,
    decimate, UV atlas, and the bake with the sampler on the mesh re-posed into the photo pose. Per photo: the
    ``TextureResult`` and its vertices in the photo pose (camera frame)."""
    from character_from_photo.pipeline import Options
    from character_from_photo.texturing.character import texture_character

    o = Options()
    out = []
    for item, photo, person, rec in recs:
        tex = texture_character(character_from_builtin(rec), texture_size=o.texture_size, target_faces=o.target_faces,
                                sampler=rec.texture_sampler, sampler_verts=rec.texture_sampler_verts)
        out.append((tex, rec.texture_sampler_verts(tex)))
    return out


def test_bake_fills_every_chart(baked):
    """Every texel inside a chart gets a colour: nothing is left at the empty (black) colour."""
    from character_from_photo.pipeline import Options

    o = Options()
    for tex, _ in baked:
        img, loop_uvs = tex.texture, tex.loop_uvs.astype(np.float64)
        S = img.shape[0]
        assert len(tex.faces) <= 1.05 * o.target_faces and img.shape == (o.texture_size, o.texture_size, 4)
        assert np.all(img[..., 3] == 255)
        # every triangle big enough to hold texels has its centroid texel coloured
        e1, e2 = (loop_uvs[:, 1] - loop_uvs[:, 0]) * S, (loop_uvs[:, 2] - loop_uvs[:, 0]) * S
        big = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > 8.0
        cen = loop_uvs[big].mean(axis=1)
        cols = np.clip((cen[:, 0] * S).astype(int), 0, S - 1)
        rows = np.clip(((1 - cen[:, 1]) * S).astype(int), 0, S - 1)
        assert big.sum() > 1000
        assert not np.any(np.all(img[rows, cols, :3] == 0, axis=1))


# The front view: the finished character (decimated, baked texture) re-posed into the photo pose and seen
# from the camera the fit estimated, i.e. the character as it stands in the photo, against the ground-truth render
# (the fixture's photo), over the pixels both show the person (where only one does is the silhouette's business:
# test_silhouette_iou_from_the_estimated_camera). Rendered by builtin_eval's z-buffer and texel lookup, not the
# code under test. Measured (dB): a_pose_average 26.4, walking_slim_skirt 25.0, arms_raised_heavy 26.8 — by design
# below a plain projection's 31.9 / 30.1 / 30.2: the texture damps the studio light's specular highlights and shading
# (builtin_texture: -2 to -3 dB), puts the photo's face on the head's own features (-1 dB) and leaves the pixels
# around limbs in front to the fill (-0.4 dB). Control: the same render with the texture 1 % of the person's height
# off (the camera moved by that much): 22.9-23.2 dB, and must fail.
FRONT_PSNR_MIN = 24.0


def test_front_view_texture_psnr(recs, baked):
    from builtin_eval import camera_matrix, ours_to_opencv, psnr, render_texture

    for (item, photo, person, rec), (tex, posed) in zip(recs, baked):
        H, W = item["mask"].shape
        K = camera_matrix(rec.camera)
        img, cov = render_texture(ours_to_opencv(posed), tex.faces, tex.loop_uvs, tex.texture, K, H, W)
        both = cov & item["mask"]
        assert both.sum() > 0.9 * item["mask"].sum()
        front = psnr(img[both], photo.rgb[both])
        K_off = K.copy()
        K_off[1, 2] += 0.01 * item["height_px"]
        img_off, cov_off = render_texture(ours_to_opencv(posed), tex.faces, tex.loop_uvs, tex.texture, K_off, H, W)
        both_off = cov_off & item["mask"]
        off = psnr(img_off[both_off], photo.rgb[both_off])
        print(f"{item['name']}: front-view PSNR {front:.1f} dB; texture 1 % of the height off {off:.1f} dB")
        assert front >= FRONT_PSNR_MIN, f"{item['name']}: front-view texture PSNR {front:.1f} dB"
        if item["name"] in PATTERNED:   # a plain dress looks the same moved by 8 px: the control means nothing there
            assert off < FRONT_PSNR_MIN


def test_back_through_the_baked_texture_is_not_background(recs, baked):
    """The finished character from behind (turned 180° about its pelvis, seen from the photo camera, through the
    baked texture): it covers most of the person's area, and almost none of it has the background's colour or the
    bake's empty (black) colour."""
    from builtin_eval import camera_matrix, ours_to_opencv, render_texture

    for (item, photo, person, rec), (tex, posed) in zip(recs, baked):
        H, W = item["mask"].shape
        back = _turn(posed, rec.fit.joints[0], np.pi)
        img, cov = render_texture(ours_to_opencv(back), tex.faces, tex.loop_uvs, tex.texture,
                                  camera_matrix(rec.camera), H, W)
        _check_back(item, photo, img, cov, "baked")


def test_character_from_builtin(recs):
    """The rest-pose character keeps its surface on Anny's own rest body (Anny's forward with the rest
    rotations; Anny is checked against the anny package): each vertex's height above the fitted body in the
    photo is its height above the rest body. (Re-posing the rest mesh gives the photo mesh back for any
    weights, so it proves nothing about them; this does, see test_unpose's random-weights control.)"""
    from surface_distance import clothing_kept, height_change, quantiles_mm

    item, photo, person, rec = recs[1]
    char = character_from_builtin(rec, {"rest_pose": "A"})
    char.validate()
    assert char.n_verts == len(rec.verts) and char.vertex_colors.shape == (len(rec.verts), 3)
    from character_from_photo.rigging.unpose import rest_pose_rotations

    rest_body = rec.model.forward(rec.fit.shape, rest_pose_rotations(rec.model, rec.fit.shape, "A")).verts
    nb = rec.n_body   # the body; a garment is relaxed in the rest pose on purpose (garment.relax_rest)
    change = height_change(rec.verts[:nb], rec.fit.verts, char.rest_verts[:nb], rest_body, rec.model.faces)
    print(f"{item['name']}: clothing height change quantiles 50/80/90/95/99 (mm): {quantiles_mm(change)}")
    assert clothing_kept(change)
    # rest pose is upright: feet below the head
    names = list(char.joint_names)
    assert char.rest_joints[names.index("head"), 1] > char.rest_joints[names.index("foot.L"), 1] + 1.0


def test_progress_and_cancel(recs):
    from character_from_photo.errors import CancelledError

    item, photo, person, rec = recs[2]
    seen = []
    reconstruct_builtin(photo, person, {"texture": False}, progress=lambda f, s: seen.append((f, s)))
    fr = [f for f, _ in seen]
    assert len(fr) >= 5 and fr[0] == 0.0 and fr[-1] >= 0.79 and all(b >= a - 1e-9 for a, b in zip(fr, fr[1:]))
    assert all(isinstance(s, str) and s for _, s in seen)

    calls = []

    def cancel_after_three(f, s):
        calls.append(f)
        if len(calls) > 3:
            raise CancelledError("Cancelled by the user; nothing was added.")
    with pytest.raises(CancelledError):
        reconstruct_builtin(photo, person, progress=cancel_after_three)

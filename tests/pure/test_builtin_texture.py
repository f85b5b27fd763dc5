"""The built-in texture on renders with known truth (tests/fixtures/render_texture_cases.py): nothing painted where
it was hidden, the face in its place, a back that belongs to the clothes.

Each case goes through the product as a user runs it (person stage, reconstruction, rig, decimation, UV atlas, bake at
the product's defaults). The finished character is judged in its rest pose, where the parts are apart, by oracles
that share no code with the texturing: the texture is read by scipy's ``map_coordinates`` at random points of the
rest mesh (through the character's UVs); each point finds its truth at the same point of the true body: the
character's surface is the fitted body displaced (its vertex i is the body model's vertex i, as is the true body's),
so a point's true counterpart is its triangle's nearest corner (no spatial alignment of two differently shaped
bodies, whose nearest points behind a concave lower back land centimetres lower on the buttocks). The truth's
appearance at a vertex is what a camera shows of it: the front render where the true camera sees it (depth within
1 cm), else the render from behind (the body turned 180° under the same camera and light), both through
builtin_eval's own z-buffer; the hands-on-body case hides the chest from both, and those points are left out of the
error numbers. Garment edges are measured on the true body in the same rest pose.
"""

import numpy as np
import pytest

from builtin_eval import opencv_project, zbuffer_raster
from render_texture_cases import load_cases, own_corners
from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
from character_from_photo.inference.photo.person import detect_person
from character_from_photo.inference.photo.load import load_photo

N_POINTS = 120_000
INTERIOR_M = 0.03   # colour errors are measured this far inside a garment's edge on the true body (the truth's
#                     edges are drawn at the body mesh's vertex spacing, 2-3 cm on the torso)
CORNER_NEAR_M = 0.008  # a facial corner is judged by the seen vertices this close to it (1.5× if fewer than 5)
# the bound, 2 % of the head's height, on the face seen from the front; 3 % on the face turned 20°, whose far
# mouth corner lands 2.8 % off: the face mesh model itself puts that corner 3 px (2.3 %) beside it (BlazePose too)
CORNER_TOL = {"hands_print_hair": 0.02, "open_jacket": 0.03}


@pytest.fixture(scope="module")
def cases():
    return load_cases()


def _visible_colours(verts, faces, photo, K, R, t, nb):
    """Per body vertex (first ``nb``): the photo's colour where the camera sees it (depth within 1 cm of the front
    surface, 2 px inside the silhouette), and whether it does."""
    from scipy.ndimage import binary_erosion, map_coordinates

    H, W = photo.shape[:2]
    X = verts @ np.asarray(R).T + np.asarray(t)
    uv, z = opencv_project(K, X)
    fid, bary = zbuffer_raster(uv, z, faces, H, W)
    cov = fid >= 0
    depth = np.full((H, W), np.inf)
    depth[cov] = np.einsum("nk,nk->n", bary[cov], z[faces[fid[cov]]])
    inner = binary_erosion(cov, iterations=2)
    u = uv[:nb]
    r = np.clip(u[:, 1].astype(int), 0, H - 1)
    c = np.clip(u[:, 0].astype(int), 0, W - 1)
    seen = inner[r, c] & (z[:nb] <= depth[r, c] + 0.01)
    col = np.stack([map_coordinates(photo[..., k], [u[:, 1] - 0.5, u[:, 0] - 0.5], order=1, mode="nearest")
                    for k in range(3)], 1)
    return col, seen


def evaluate(it, rec, model):
    """The finished character of one case and, at random points of its rest-pose surface, the texture's colour, the
    true label and vertex, the truth's appearance (NaN where no camera sees it), and whether it is a front point
    (the photo sees it) or a back point (only the render from behind does)."""
    from scipy.ndimage import map_coordinates
    from scipy.spatial import cKDTree
    from character_from_photo.pipeline import Options
    from character_from_photo.geometry.mesh import vertex_normals
    from character_from_photo.rigging.unpose import rest_pose_rotations
    from character_from_photo.texturing.character import texture_character

    o = Options()
    ch = texture_character(character_from_builtin(rec), texture_size=o.texture_size, target_faces=o.target_faces,
                           sampler=rec.texture_sampler, sampler_verts=rec.texture_sampler_verts)
    nb = it["body_vertex_count"]
    c = it["camera"]
    photo = load_photo(it["photo"]).rgb.astype(np.float64)
    front, seen_f = _visible_colours(it["verts"], it["faces"], photo, c["K"], c["R"], c["t"], nb)
    back, seen_b = _visible_colours(it["back_verts"], it["faces"], it["back_photo"], c["K"], c["R"], c["t"], nb)
    appearance = np.where(seen_f[:, None], front, np.where(seen_b[:, None], back, np.nan))
    # the truth in the rest pose (A-pose, its own shape), where its garments' edges are measured
    T = model.forward(it["shape"], rest_pose_rotations(model, it["shape"], "A")).verts
    # random points on the character's rest surface, area-weighted, with their texture colour
    rng = np.random.default_rng(0)
    V, F = ch.rest_verts, np.asarray(ch.faces)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    f = rng.choice(len(F), N_POINTS, p=area / area.sum())
    b = rng.dirichlet(np.ones(3), N_POINTS)
    P = np.einsum("nk,nkc->nc", b, V[F[f]])
    N = np.einsum("nk,nkc->nc", b, vertex_normals(V, F)[F[f]])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    tuv = np.einsum("nk,nkc->nc", b, np.asarray(ch.loop_uvs, np.float64)[f])
    tex = ch.texture[..., :3].astype(np.float64) / 255.0
    S = tex.shape[0]
    colour = np.stack([map_coordinates(tex[..., k], [(1 - tuv[:, 1]) * S - 0.5, tuv[:, 0] * S - 0.5], order=1,
                                       mode="nearest") for k in range(3)], 1)
    # the same point of the true body: the character's surface is the fitted body displaced (its vertex i is body
    # vertex i), so a point's true counterpart is its triangle's nearest corner on the true body — no alignment
    # or nearest-point search (which, behind a concave lower back, lands on the buttocks centimetres lower)
    assert ch.n_verts == nb, "the check reads the truth by the body's vertex numbers"
    tv = F[f, np.argmax(b, axis=1)]
    # distance of every true vertex from the nearest vertex of another label (a garment's edge)
    lab = it["labels"]
    edge = np.full(len(T), np.inf)
    for k in np.unique(lab):
        edge[lab == k] = cKDTree(T[lab != k]).query(T[lab == k])[0]
    return dict(character=ch, rec=rec, points=P, normals=N, colour=colour, label=lab[tv], truth=appearance[tv],
                front=seen_f[tv], back=~seen_f[tv] & seen_b[tv], vertex=tv, interior=edge[tv] > INTERIOR_M,
                item=it, photo=photo, truth_rest=T, appearance=appearance, truth_seen=seen_f)


@pytest.fixture(scope="module")
def results(cases):
    from character_from_photo.rigging.body.anny import load_anny

    model = load_anny()
    out = {}
    for name, it in cases.items():
        photo = load_photo(it["photo"])
        out[name] = evaluate(it, reconstruct_builtin(photo, detect_person(photo)), model)
    return out


def _err(a, b):
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def _colour_of(label):
    """A true label's colour as the flat-lit photo shows it: the renderer's colour attribute is linear, shown through
    Blender's Standard view transform (the sRGB encoding)."""
    from render_texture_cases import COLOURS

    c = np.asarray(COLOURS[label], dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def test_back_colour_error_within_1_5x_the_front(results):
    """Per garment (the torso's shirt or jacket, the trousers, the long hair): the mean colour error of the back
    points against the render from behind stays within 1.5× that of the front points against the photo, over the
    points at least ``INTERIOR_M`` inside the garment's edges (where the garment is, not where its edge is). The open
    jacket's front middle is the white shirt, its true back the jacket; the long hair covers the back of the head."""
    for name, r in results.items():
        groups = {"torso garment": ("shirt", "jacket"), "trousers": ("bottom",)}
        if name == "hands_print_hair":
            groups["hair"] = ("hair",)
        for what, labels in groups.items():
            sel = np.isin(r["label"], labels) & ~np.isnan(r["truth"][:, 0]) & r["interior"]
            fr, bk = sel & r["front"], sel & r["back"]
            assert fr.sum() > 300 and bk.sum() > 300, f"{name} {what}: {fr.sum()} front, {bk.sum()} back points"
            ef, eb = _err(r["colour"][fr], r["truth"][fr]), _err(r["colour"][bk], r["truth"][bk])
            print(f"{name} {what}: colour error front {ef:.4f}, back {eb:.4f} (ratio {eb / ef:.2f})")
            assert eb <= 1.5 * ef, f"{name} {what}: back error {eb:.4f} > 1.5 × front {ef:.4f}"


def _classify(r, colours):
    """Index into ``labels`` of the case's label whose colour (``_colour_of``) is nearest to each colour, and those
    labels."""
    labels = [k for k in np.unique(r["label"])]
    refs = np.stack([_colour_of(k) for k in labels])
    return np.argmin(np.linalg.norm(colours[:, None] - refs[None], axis=2), axis=1), labels


def test_front_print_is_absent_from_the_back(results):
    """The magenta print on the shirt's front: where the photo shows it, the texture has it; on the shirt's back
    (points the photo does not see) almost nothing is nearer in colour to the print than to every other garment."""
    r = results["hands_print_hair"]
    front_print = (r["label"] == "print") & r["front"]
    back = np.isin(r["label"], ("shirt", "print")) & ~r["front"]
    k, labels = _classify(r, r["colour"])
    is_print = k == labels.index("print")
    on_front, on_back = is_print[front_print].mean(), is_print[back].mean()
    print(f"print colour on the print's front points {100 * on_front:.1f}%, on the shirt's back {100 * on_back:.2f}%")
    assert on_front > 0.7, "the print is not where the photo shows it (the check could not see it)"
    assert on_back < 0.002, f"{100 * on_back:.2f}% of the shirt's back has the print's colour"


def test_no_torso_point_has_the_hand_colour(results):
    """Hands resting on the belly and the chest: in the rest pose no point of the torso (any torso garment) is nearer
    in colour to the gloves than to every other garment, while most of the gloves' front is (the control)."""
    from character_from_photo.texturing.photo import parts as tp

    r = results["hands_print_hair"]
    k, labels = _classify(r, r["colour"])
    is_glove = k == labels.index("hand")
    model_parts = tp.vertex_parts(r["rec"].model.weights, r["rec"].model.joint_names)
    torso = model_parts[r["vertex"]] == tp.TORSO
    gloves = is_glove[(r["label"] == "hand") & r["front"]].mean()
    print(f"glove colour: {is_glove[torso].sum()} of {torso.sum()} torso points; on the gloves' front "
          f"{100 * gloves:.1f}%")
    assert gloves > 0.25     # the check sees the gloves' colour (measured 35-62 %: the fitted hands sit off the photo's)
    assert is_glove[torso].sum() == 0, f"{is_glove[torso].sum()} torso points have the hand colour"


def test_long_hair_covers_the_back_of_the_head(results):
    """The long hair the photo shows framing the face and at the sides of the neck covers the back of the head and
    neck: nearly all of it is nearer in colour to the hair than to the skin or anything else."""
    r = results["hands_print_hair"]
    k, labels = _classify(r, r["colour"])
    back = (r["label"] == "hair") & r["back"] & r["interior"]
    share = (k[back] == labels.index("hair")).mean()
    print(f"hair colour on the back of the head: {100 * share:.1f}% of {back.sum()} points")
    assert share > 0.9


@pytest.mark.oracle   # the head's own corners come from the anny package's segmentation (Python 3.11 tier)
def test_eye_and_mouth_corners_land_on_the_head_s_own(results):
    """The photo's eyes and mouth on the character's head: the head's own eye corners (the ends of its eyelid
    openings) and mouth corners (the ends of its lips' parting line) take their colour from where the photo shows
    those corners, within 2 % of the head's height. Measured through the whole texture stage: the character is baked
    again from an image of the photo's size whose colours encode the pixel's position (over the head's box, so 8-bit
    texels resolve well under a pixel), read at the UVs of the vertices within ``CORNER_NEAR_M`` of each corner that
    the photo shows on both bodies (the nearest texel, by scipy; the corner vertex itself sits in a crease facing away)
    and compared with the same vertices of the true body projected by the true camera (same topology), median per
    corner; the
    head's height is the true crown-to-chin extent in pixels."""
    from scipy.ndimage import map_coordinates
    from character_from_photo.pipeline import Options
    from character_from_photo.geometry.mesh import vertex_normals
    from character_from_photo.texturing.character import texture_character

    o = Options()
    worst = {}
    for name, r in results.items():
        rec, it = r["rec"], r["item"]
        model = rec.model
        corners, crown, chin = own_corners(model)
        c = it["camera"]
        nb = it["body_vertex_count"]
        true_px, _ = opencv_project(c["K"], it["verts"][:nb] @ np.asarray(c["R"]).T + np.asarray(c["t"]))
        ids = np.array([i for pair in corners.values() for i in pair])
        height = true_px[chin, 1] - true_px[crown, 1]
        H, W = it["mask"].shape
        x0, y0 = true_px[ids].min(axis=0) - 60
        span = 160.0
        yy, xx = np.mgrid[0:H, 0:W]
        coords = np.stack([np.clip((xx + 0.5 - x0) / span, 0, 1), np.clip((yy + 0.5 - y0) / span, 0, 1),
                           np.zeros((H, W))], -1)
        coded = rec.texture.with_image(coords)
        ch = texture_character(character_from_builtin(rec), texture_size=o.texture_size, target_faces=o.target_faces,
                               sampler=coded.photo_sampler, sampler_verts=rec.texture_sampler_verts)
        assert ch.n_verts == nb, "the check reads the corners by the body's vertex numbers"
        F = np.asarray(ch.faces)
        tex = ch.texture[..., :3].astype(np.float64) / 255.0
        S = tex.shape[0]
        # the corner's surroundings the photo shows (a corner itself sits in a crease that faces away)
        N = vertex_normals(rec.verts, rec.faces)
        conf = rec.texture.photo_sampler(rec.verts, N)[:, 3]
        T0 = np.asarray(model.template)
        vf, vk = np.unique(F.reshape(-1), return_index=True)
        corner_of = dict(zip(vf, vk))
        uvs = np.asarray(ch.loop_uvs, np.float64).reshape(-1, 2)
        for feat, pair in corners.items():
            for v in pair:
                for reach in (CORNER_NEAR_M, 1.5 * CORNER_NEAR_M):
                    near = np.nonzero((np.linalg.norm(T0 - T0[v], axis=1) < reach) & (conf >= 0.99) &
                                      r["truth_seen"])[0]
                    if len(near) >= 5:
                        break
                assert len(near) >= 3, f"{name} {feat}: the photo shows too little around corner {v}"
                u = uvs[[corner_of[i] for i in near]]
                # the nearest texel (its neighbours in a crease may not be baked from the photo); a texel stores
                # the sampled value as sRGB bytes
                px = np.stack([map_coordinates(tex[..., ch_], [(1 - u[:, 1]) * S - 0.5, u[:, 0] * S - 0.5], order=0)
                               for ch_ in (0, 1)], 1)
                got = np.array([x0, y0]) + span * px
                d = float(np.median(np.linalg.norm(got - true_px[near], axis=1))) / height
                print(f"{name} {feat} corner (vertex {v}, {len(near)} around it): {d * 100:.2f}% of the head's "
                      f"height from where the photo shows it")
                worst[f"{name} {feat} ({v})"] = d
    bad = {k: f"{100 * d:.2f}%" for k, d in worst.items() if d > CORNER_TOL[k.split()[0]]}
    assert not bad, f"facial corners off by more than allowed (CORNER_TOL): {bad}"


@pytest.mark.oracle
def test_the_face_alignment_uses_the_head_sown_corners():
    """The product's facial feature vertices (texture_face.FEATURES) are the corners the segmentation gives."""
    from character_from_photo.texturing.photo.face import FEATURES
    from character_from_photo.rigging.body.anny import load_anny

    corners, _, _ = own_corners(load_anny())
    by_name = {f[0]: f[1] for f in FEATURES}
    assert by_name["left eye, inner corner"] == (corners["eye.L"][0],)
    assert by_name["left eye, outer corner"] == (corners["eye.L"][1],)
    assert by_name["right eye, outer corner"] == (corners["eye.R"][0],)
    assert by_name["right eye, inner corner"] == (corners["eye.R"][1],)
    assert by_name["mouth, right corner"] == (corners["mouth"][0],)
    assert by_name["mouth, left corner"] == (corners["mouth"][1],)


# ------------------------------------------------------------------ garments as regions (issue 28): the label cases
# per case, each garment and the true labels that make it (a garment's own print counts as the garment), and the
# labels whose colour its back may have (a jersey's back is the jersey: its letters and number are on the front)
LABEL_GARMENTS = {
    "jersey_front_letters": {"jersey": (("jersey", "letters", "number"), ("jersey",)),
                             "trousers": (("bottom",), ("bottom",))},
    "patterned_skirt": {"shirt": (("shirt",), ("shirt",)), "skirt": (("skirt", "flower"), ("skirt", "flower"))},
}


# the patterned skirt is not met yet (issue 28's next step): its thighs' backs take the shins' skin at the knee (the
# band fill's side colour there, a garment of the thigh at that height) and a flat ground colour loses to a print
# all round by more than 1.2× the front's error (main: the same numbers)
LABEL_CASE_PARAMS = ["jersey_front_letters",
                     pytest.param("patterned_skirt", marks=pytest.mark.xfail(strict=True, reason="issue 28: not yet"))]


@pytest.fixture(scope="module")
def label_results():
    from character_from_photo.rigging.body.anny import load_anny

    model = load_anny()
    out = {}
    for name, it in load_cases(labelling=True).items():
        photo = load_photo(it["photo"])
        out[name] = evaluate(it, reconstruct_builtin(photo, detect_person(photo)), model)
    return out


@pytest.mark.parametrize("case", LABEL_CASE_PARAMS)
def test_garment_backs_within_1_2x_the_front(label_results, case):
    """Issue 28, per garment of the label cases (a jersey whose letters and number cross its front to its sides, a
    skirt with a print all round): the mean colour error of the back points against the render from behind stays
    within 1.2× that of the front points against the photo, over points ``INTERIOR_M`` inside the garment's edges.
    The jersey's true back is plain jersey; the skirt's back has the print."""
    bad = []
    for name, r in [(case, label_results[case])]:
        for what, (labels, _) in LABEL_GARMENTS[name].items():
            sel = np.isin(r["label"], labels) & ~np.isnan(r["truth"][:, 0]) & r["interior"]
            fr, bk = sel & r["front"], sel & r["back"]
            assert fr.sum() > 300 and bk.sum() > 300, f"{name} {what}: {fr.sum()} front, {bk.sum()} back points"
            ef, eb = _err(r["colour"][fr], r["truth"][fr]), _err(r["colour"][bk], r["truth"][bk])
            print(f"{name} {what}: colour error front {ef:.4f}, back {eb:.4f} (ratio {eb / ef:.2f})")
            if eb > 1.2 * ef:
                bad.append(f"{name} {what}: back error {eb:.4f} > 1.2 × front {ef:.4f}")
    assert not bad, bad


@pytest.mark.parametrize("case", LABEL_CASE_PARAMS)
def test_no_garment_back_coloured_like_another(label_results, case):
    """Issue 28: on the back of every garment of the label cases (points the photo does not show, ``INTERIOR_M``
    inside its edges), at most 1 % of the points are nearer in colour to another label of the case (another garment,
    skin, hair, or a front-only print: the jersey's letters) than to every label the garment's back may have."""
    bad = []
    for name, r in [(case, label_results[case])]:
        k, labels = _classify(r, r["colour"])
        for what, (mine, back_ok) in LABEL_GARMENTS[name].items():
            back = np.isin(r["label"], mine) & ~r["front"] & r["interior"]
            other = ~np.isin(np.asarray(labels)[k[back]], back_ok)
            worst = {lab: float((np.asarray(labels)[k[back]] == lab).mean()) for lab in labels if lab not in back_ok}
            print(f"{name} {what}: {100 * other.mean():.2f}% of {back.sum()} back points coloured like another "
                  f"label; by label: { {a: round(100 * b, 2) for a, b in worst.items() if b > 0} }")
            if max(worst.values()) > 0.01:
                bad.append(f"{name} {what}: {100 * max(worst.values()):.1f}% of its back coloured like "
                           f"{max(worst, key=worst.get)}")
    assert not bad, bad

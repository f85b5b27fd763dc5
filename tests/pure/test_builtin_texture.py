"""The built-in texture on renders with known truth (tests/fixtures/render_texture_cases.py): nothing painted where
it was hidden, the face in its place, a back that belongs to the clothes.

Each case goes through the product as a user runs it (person stage, reconstruction, rig, decimation, UV atlas, bake at
the product's defaults). The finished character is judged in its rest pose, where the parts are apart, by oracles
that share no code with the texturing: the texture is read by scipy's ``map_coordinates`` at random points of the
rest mesh (through the character's UVs); each point finds its truth on the true body put in the same rest pose
(A-pose, the truth's own shape) and aligned to the character's skeleton by a similarity (Umeyama on the joints),
nearest true vertex facing the same way. The truth's appearance at a vertex is what a camera shows of it: the front
render where the true camera sees it (depth within 1 cm), else the render from behind (the body turned 180° under the
same camera and light), both through builtin_eval's own z-buffer; the hands-on-body case hides the chest from both,
and those points are left out of the error numbers.
"""

import numpy as np
import pytest

from builtin_eval import opencv_project, umeyama, zbuffer_raster
from character_from_photo.inference.builtin_path import character_from_builtin, reconstruct_builtin
from character_from_photo.inference.person import detect_person
from character_from_photo.inference.photo import load_photo

CASE_SCRIPT = "render_texture_cases.py"
N_POINTS = 120_000


def load_cases():
    """Rendered cases: the photo-stage items (``photo_fixture.load_photos``) with their truth and back render."""
    from pathlib import Path
    import photo_fixture

    here = Path(photo_fixture.__file__).resolve().parent
    key = [here / "render_people.py"] + [photo_fixture.ROOT / f for f in ("rigging/anny.py", "rigging/skinning.py",
                                                                        "rigging/body_model.py",
                                                                        "assets/anny/PROVENANCE.json")]
    folder = photo_fixture.render_photos(base=photo_fixture.ROOT / "build" / "fixtures" / "texture_cases",
                                         script=here / CASE_SCRIPT, key_files=key)
    items = photo_fixture.load_photos(folder)
    for it in items:
        d = Path(it["photo"]).parent
        with np.load(d / "truth.npz") as z:
            it["labels"] = z["labels"].astype(str)
            it["truth_colours"] = z["colours"]
        from PIL import Image
        it["back_photo"] = np.asarray(Image.open(d / "back" / "photo.png").convert("RGB"), np.float64) / 255.0
        with np.load(d / "back" / "mesh.npz") as z:
            it["back_verts"] = z["verts"]
    return {it["name"]: it for it in items}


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
    from character_from_photo.rigging.mesh import vertex_normals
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
    # the truth in the character's rest pose (A-pose, true shape), aligned on the skeleton
    posed = model.forward(it["shape"], rest_pose_rotations(model, it["shape"], "A"))
    align = umeyama(posed.joints, ch.rest_joints)
    T = align(posed.verts)
    TN = vertex_normals(T, model.faces)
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
    # nearest true vertex facing the same way (of 8 candidates)
    _, j = cKDTree(T).query(P, k=8)
    agree = np.einsum("nc,nkc->nk", N, TN[j]) > 0.3
    tv = j[np.arange(N_POINTS), np.where(agree.any(1), np.argmax(agree, axis=1), 0)]
    return dict(character=ch, rec=rec, points=P, normals=N, colour=colour, label=it["labels"][tv],
                truth=appearance[tv], front=seen_f[tv], back=~seen_f[tv] & seen_b[tv], vertex=tv, item=it)


@pytest.fixture(scope="module")
def results(cases):
    from character_from_photo.rigging.anny import load_anny

    model = load_anny()
    out = {}
    for name, it in cases.items():
        photo = load_photo(it["photo"])
        out[name] = evaluate(it, reconstruct_builtin(photo, detect_person(photo)), model)
    return out


def _err(a, b):
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def _colour_of(r, label, where="front"):
    """The photo's median appearance of a true label (front render where seen, else the back render)."""
    sel = (r["label"] == label) & ~np.isnan(r["truth"][:, 0])
    sel &= r["front"] if where == "front" else r["back"]
    return np.median(r["truth"][sel], axis=0)


TORSO_LABELS = ("shirt", "print", "jacket", "undershirt")


def test_back_colour_error_within_1_5x_the_front(results):
    """Per garment (the torso's shirt or jacket, the trousers) and for the back of the head: the mean colour error
    of the back points against the render from behind stays within 1.5× that of the front points against the
    photo. The open jacket's front middle is the white shirt; its true back is the jacket."""
    for name, r in results.items():
        groups = {"torso garment": ("shirt", "jacket"), "trousers": ("bottom",)}
        if name == "hands_print_hair":
            groups["hair"] = ("hair",)
        for what, labels in groups.items():
            sel = np.isin(r["label"], labels) & ~np.isnan(r["truth"][:, 0])
            fr, bk = sel & r["front"], sel & r["back"]
            assert fr.sum() > 300 and bk.sum() > 300, f"{name} {what}: {fr.sum()} front, {bk.sum()} back points"
            ef, eb = _err(r["colour"][fr], r["truth"][fr]), _err(r["colour"][bk], r["truth"][bk])
            print(f"{name} {what}: colour error front {ef:.3f}, back {eb:.3f} (ratio {eb / ef:.2f})")
            assert eb <= 1.5 * ef, f"{name} {what}: back error {eb:.3f} > 1.5 × front {ef:.3f}"


def _classify(r, colours):
    """Index into ``labels`` of the true label whose photo colour (median of its front appearance) is nearest to each
    colour, and those labels."""
    labels = [k for k in np.unique(r["label"]) if ((r["label"] == k) & r["front"]).sum() > 50]
    refs = np.stack([_colour_of(r, k) for k in labels])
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
    in colour to the gloves than to every other garment, while most of the gloves' front is."""
    from character_from_photo.inference import texture_parts as tp

    r = results["hands_print_hair"]
    k, labels = _classify(r, r["colour"])
    is_glove = k == labels.index("hand")
    model_parts = tp.vertex_parts(r["rec"].model.weights, r["rec"].model.joint_names)
    torso = model_parts[r["vertex"]] == tp.TORSO
    gloves = is_glove[(r["label"] == "hand") & r["front"]].mean()
    print(f"glove colour: {is_glove[torso].sum()} of {torso.sum()} torso points; on the gloves' front "
          f"{100 * gloves:.1f}%")
    assert gloves > 0.7
    assert is_glove[torso].sum() == 0, f"{is_glove[torso].sum()} torso points have the hand colour"

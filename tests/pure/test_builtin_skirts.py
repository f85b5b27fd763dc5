"""Every skirt and dress is a skirt (issue 27), on renders with a known rest-pose truth
(tests/fixtures/render_skirt_cases.py): a knee-length tight dress with the hands on the hips (the legs together, so
no gap between them shows anywhere), a flared and a straight mid-calf skirt in a wide stance and a floor-length
skirt while walking; trousers in a wide stance, with the hands on the hips and with one knee raised stay legs.

The truth is the renderer's own cloth ring on the same body at rest. The finished character's rest mesh is carried
into the truth's frame by the similarity (Umeyama) that maps its rest body onto the true rest body (the same Anny
topology, vertex for vertex), so the garment is judged where the body puts it, with no fit of the garment itself:
the Chamfer distance between the two rest garments (area-sampled, exact closest points), the hem's height (the mean
height of the hem ring) and the width (left to right) of every 2 cm horizontal slice. The photo-pose silhouette is scan-converted by skimage.
"""

import numpy as np
import pytest

from builtin_eval import polygon_silhouette, surface_samples, umeyama
from character_from_photo.geometry import raster
from character_from_photo.geometry.proximity import closest_points
from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
from character_from_photo.inference.photo.load import load_photo
from character_from_photo.inference.photo.person import detect_person

SKIRTS = ("tight_dress_hands_on_hips", "midi_skirt_wide_stance", "straight_midi_wide_stance", "floor_skirt_walking")
LEGS = ("trousers_wide_stance", "trousers_hands_on_hips", "trousers_knee_raised")
SLICE_M = 0.02


@pytest.fixture(scope="module")
def cases():
    from pathlib import Path
    import photo_fixture

    here = Path(photo_fixture.__file__).resolve().parent
    key = [here / "render_people.py"] + [photo_fixture.ROOT / f for f in (
        "rigging/body/anny.py", "rigging/body/skinning.py", "rigging/body/model.py", "rigging/unpose.py",
        "assets/anny/PROVENANCE.json")]
    folder = photo_fixture.render_photos(base=photo_fixture.ROOT / "build" / "fixtures" / "skirt_cases",
                                         script=here / "render_skirt_cases.py", key_files=key)
    out = {}
    for item in photo_fixture.load_photos(folder):
        with np.load(Path(item["photo"]).parent / "truth.npz") as z:
            item.update({k: z[k] for k in z.files})
        photo = load_photo(item["photo"])
        rec = reconstruct_builtin(photo, detect_person(photo), {"texture": False})
        out[item["name"]] = (item, rec, character_from_builtin(rec) if rec.garment is not None else None)
    return out


def rest_garment_in_truth_frame(item, rec, ch):
    """The character's rest garment, carried by the similarity from its rest body to the true rest body."""
    nb = rec.n_body
    to_truth = umeyama(ch.rest_verts[:nb], item["rest_body_verts"])
    return to_truth(ch.rest_verts[nb:]), np.asarray(rec.garment.faces)


def garment_numbers(item, rec, ch):
    """Chamfer (m), hem height error (m) and the widest slice ratio (ours / truth) of the rest garment."""
    verts, faces = rest_garment_in_truth_frame(item, rec, ch)
    tv, tf = item["rest_garment_verts"], item["rest_garment_faces"]
    d1 = closest_points(tv, tf, surface_samples(verts, faces, 30000, 1)).distance
    d2 = closest_points(verts, faces, surface_samples(tv, tf, 30000, 2)).distance
    chamfer = 0.5 * (d1.mean() + d2.mean())
    # the hem: the mean height of the lowest ring (the truth's is level)
    hem = verts[rec.garment.t >= rec.garment.t.max() - 1e-9, 1].mean() - tv[:, 1].min()
    # slices over the height both garments span, below the waist band (the top ring is tucked into the hips)
    top = min(verts[:, 1].max(), tv[:, 1].max()) - SLICE_M
    bottom = max(verts[:, 1].min(), tv[:, 1].min())
    worst = 0.0
    for y in np.arange(bottom + 0.5 * SLICE_M, top, SLICE_M):
        ours = verts[np.abs(verts[:, 1] - y) < 0.5 * SLICE_M, 0]
        truth = tv[np.abs(tv[:, 1] - y) < 0.5 * SLICE_M, 0]
        if len(ours) and len(truth):
            worst = max(worst, np.ptp(ours) / np.ptp(truth))
    return chamfer, hem, worst


def test_a_tight_dress_is_found_on_the_first_fit_with_its_hem_where_the_photo_shows_it(cases):
    """The garment search on the first fit (before the limbs are refined), where the tight dress's bridge between
    the fitted legs runs on past its hem down to the touching ankles (as on pshuman_3930, where the refined fit does
    no better): the hem's step finds it, and its lowest row lies within 3 cm of the true hem's lowest point in the
    photo (the render's posed cloth projected by the true camera)."""
    from character_from_photo.inference.builtin import fit as body_fit, garment, surface
    from character_from_photo.inference.builtin.path import vertex_parts
    from character_from_photo.rigging.body.anny import load_anny

    item, rec, _ = cases["tight_dress_hands_on_hips"]
    model = load_anny()
    photo = load_photo(item["photo"])
    person = detect_person(photo)
    fit = body_fit.fit_body(person, model, {})
    labels, owner, cam, m, person_px = surface.part_layout(fit.verts, fit.faces, vertex_parts(model),
                                                           np.asarray(person.mask, bool), fit.camera)
    found = garment.find_lower_garment(fit.verts, fit.joints, model.joint_names, labels, owner, m, cam, person_px)
    assert found is not None, "the tight dress over touching legs was not found"
    c = item["camera"]
    cloth = item["verts"][item["body_vertex_count"]:]
    X = cloth @ np.asarray(c["R"]).T + np.asarray(c["t"])
    rows = (X[:, 1] / X[:, 2] * c["K"][1][1] + c["K"][1][2]) * cam["height"] / item["mask"].shape[0]
    body = item["verts"][:item["body_vertex_count"]]
    metre_px = person_px / np.ptp(body[:, 1])
    hem = found["ys"][-1] + 1.0                      # the lowest garment row's bottom edge
    assert abs(hem - rows.max()) <= 0.03 * metre_px, \
        f"hem row {hem:.1f} against the true {rows.max():.1f} ({100 * (hem - rows.max()) / metre_px:+.1f} cm)"


def test_every_skirt_is_found_and_trousers_stay_legs(cases):
    for name, (item, rec, _) in cases.items():
        assert (rec.garment is not None) == (name in SKIRTS), f"{name}: garment found {rec.garment is not None}"


def test_a_raised_knee_stays_legs(cases):
    """One knee raised across the standing leg, the legs overlapping in the view: the outline steps in below the
    raised knee from both sides, as under a tight dress's hem; but there the fitted legs reach past the outline
    (the foreshortened thigh is the legs' own outline), where a dress stands off them."""
    assert cases["trousers_knee_raised"][1].garment is None


# known gaps, measured (issue 27's drape solve is the next step): the walking floor-length skirt's rings are level
# photo rows, so its tilted hem is put at its lowest point all round (rest Chamfer 3.66 cm, hem 3.6 cm low); in a
# wide stance the hem curves down between the legs below the last row the legs' gap is filled in (photo IoU 0.925
# flared, 0.909 straight; following the curve to where the legs show apart passes the IoU, 0.931 and 0.945, but
# puts the level rest hem 4.2 and 4.5 cm low)
WALKING_GAP = pytest.mark.xfail(strict=True, reason="level rings under a tilted hem: Chamfer 3.7 cm, hem 3.6 cm low")
CURVED_HEM_GAP = pytest.mark.xfail(strict=True, reason="the hem's curve between the legs is not covered: IoU 0.91-0.93")


@pytest.mark.parametrize("name", list(SKIRTS[:3]) + [pytest.param(SKIRTS[3], marks=WALKING_GAP)])
def test_the_rest_skirt_matches_the_true_one(cases, name):
    item, rec, ch = cases[name]
    assert rec.garment is not None, f"{name}: no garment found (the legs were split up to the hips)"
    chamfer, hem, widest = garment_numbers(item, rec, ch)
    assert chamfer <= 0.03, f"{name}: rest Chamfer to the true garment {100 * chamfer:.2f} cm"
    assert abs(hem) <= 0.03, f"{name}: the hem is {100 * hem:+.2f} cm off the true hem's height"
    assert widest <= 1.10, f"{name}: a slice of the rest garment is {widest:.2f}× the true one's width"


@pytest.mark.parametrize("name", [SKIRTS[0]] + [pytest.param(n, marks=CURVED_HEM_GAP) for n in SKIRTS[1:3]]
                         + [SKIRTS[3]] + list(LEGS))
def test_the_photo_pose_outline_holds(cases, name):
    item, rec, _ = cases[name]
    H, W = item["mask"].shape
    iou = raster.iou(polygon_silhouette(rec.verts, rec.faces, rec.camera, H, W), item["mask"])
    assert iou >= 0.93, f"{name}: silhouette IoU {iou:.3f}"

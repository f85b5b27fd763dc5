"""The learned path against the upstream code itself: PIFu (f0a9c99e) and SPIN (2476c436) outputs and crops
recorded by tools/build_learned_goldens.py from the developer's checkouts (tests/fixtures/learned_goldens/).

Oracle: the upstream classes, filled with seeded weights (tools/seeded_weights.py: each number depends only on
seed and key) and saved in their own checkpoint formats; upstream's crop tools on the committed photos. Here the
same weights are written in those formats, exported by tools/export_learned.py (the user's command), and our
runners evaluate the golden inputs. Controls: one layer of each exported graph scaled by 1 % must fail the same
checks; a crop off by a pixel, or without SPIN's contrast stretch, must fail the crop checks.
"""

import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from character_from_photo.inference.learned import hmr as hmr_mod  # noqa: E402
from character_from_photo.inference.learned import pifu as pifu_mod  # noqa: E402
from character_from_photo.inference.learned.hmr import HMR  # noqa: E402
from character_from_photo.inference.photo.load import load_photo  # noqa: E402
from character_from_photo.inference.learned.pifu import PIFu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TOOLS = ROOT / "tools"
GOLDEN = ROOT / "tests" / "fixtures" / "learned_goldens"
sys.path.insert(0, str(TOOLS))
import export_learned as E  # noqa: E402
import seeded_weights as W  # noqa: E402

# torch exports the nets (an oracle: the Python 3.11 tier only); one export per source change (cached in build/)
pytestmark = pytest.mark.oracle
pytestmark = [pytestmark, pytest.mark.slow]

FEATURE_REL = 8e-5   # geometry features: max |Δ| / max |upstream|
OCC_ABS = 1e-4       # occupancy: max |Δ|
SIGN_AGREE = 0.9999  # occupancy on the same side of 0.5
SPIN_REL = 4e-5      # rotmat, betas, camera: max |Δ| / max |upstream|, each
COLOUR_ABS = 1e-4    # colour query: max |Δ| (RGB in [0, 1])
PHOTOS = ("a", "b")


@pytest.fixture(scope="module")
def prov():
    return json.loads((GOLDEN / "PROVENANCE.json").read_text())


@pytest.fixture(scope="module")
def gold():
    with np.load(GOLDEN / "goldens.npz") as z:
        return {k: z[k] for k in z.files}


def _rel(found, expected):
    return float(np.abs(np.asarray(found, np.float64) - expected).max() / np.abs(expected).max())


def _checkpoints(prov, gold, folder):
    """The seeded weights in upstream's checkpoint files (PIFu: bare state dicts; SPIN: {'model': ...} plus
    smpl_mean_params.npz), from our nets' key sets, and their digests."""
    seeds = prov["seeds"]
    paths, digests = {}, {}
    for key, build in (("pifu_net_G", E.build_pifu_geometry), ("pifu_net_C", E.build_pifu_colour)):
        sd = W.seeded_checkpoint(build(), seeds[key])
        digests[key] = W.state_dict_digest(sd)
        paths[key] = folder / key
        torch.save(sd, paths[key])
    np.savez(folder / "smpl_mean_params.npz", pose=gold["spin_mean_pose"], shape=gold["spin_mean_shape"],
             cam=gold["spin_mean_cam"])
    net = E.build_hmr(None, str(folder / "smpl_mean_params.npz"))
    sd = W.seeded_checkpoint(net, seeds["spin_hmr"])
    for k in ("init_pose", "init_shape", "init_cam"):
        sd[k] = getattr(net, k).clone()
    digests["spin_hmr"] = W.state_dict_digest(sd)
    paths["spin_hmr"] = folder / "model_checkpoint.pt"
    torch.save({"model": sd, "optimizer": {}}, paths["spin_hmr"])
    return paths, digests


@pytest.fixture(scope="module")
def exported(prov, gold):
    """Our ONNX files from the seeded checkpoints, through export_learned's command line; cached in build/
    while the exporter's sources and the goldens are unchanged."""
    out = ROOT / "build" / "learned_golden"
    ck = out / "checkpoints"
    stamp = hashlib.sha256((GOLDEN / "PROVENANCE.json").read_bytes())
    for name in ("pifu_nets.py", "hmr_net.py", "export_learned.py", "seeded_weights.py"):
        stamp.update((TOOLS / name).read_bytes())
    stamp_file = out / "STAMP"
    if stamp_file.is_file() and stamp_file.read_text() == stamp.hexdigest():
        return out, json.loads((out / "digests.json").read_text())
    ck.mkdir(parents=True, exist_ok=True)
    paths, digests = _checkpoints(prov, gold, ck)
    rc = E.main(["--pifu-checkpoint", str(paths["pifu_net_G"]), "--pifu-colour-checkpoint", str(paths["pifu_net_C"]),
                 "--spin-checkpoint", str(paths["spin_hmr"]), "--smpl-mean-params", str(ck / "smpl_mean_params.npz"),
                 "--out", str(out)])
    assert rc == 0
    (out / "digests.json").write_text(json.dumps(digests))
    stamp_file.write_text(stamp.hexdigest())
    return out, digests


def _pifu_image(name):
    """apps/eval.py's input from the upstream crop tool's files: x/255, (x − 0.5)/0.5, × mask/255."""
    from PIL import Image

    img = np.asarray(Image.open(GOLDEN / f"pifu_crop_{name}.png").convert("RGB"), np.float32) / 255.0
    m = np.asarray(Image.open(GOLDEN / f"pifu_crop_{name}_mask.png").convert("L"), np.float32) / 255.0
    return ((img - 0.5) / 0.5 * m[..., None]).transpose(2, 0, 1)[None].copy(), m


def _spin_image(name):
    """demo.py's input from SPIN's crop: x/255, ImageNet mean/std."""
    from PIL import Image

    c = np.asarray(Image.open(GOLDEN / f"spin_crop_{name}.png").convert("RGB"), np.float32) / 255.0
    return ((c - hmr_mod.IMG_NORM_MEAN) / hmr_mod.IMG_NORM_STD).transpose(2, 0, 1)[None].astype(np.float32).copy()


def pifu_figures(models_dir, gold):
    """Agreement of our PIFu runner (ONNX) with upstream on the golden input and points."""
    p = PIFu(str(models_dir)).encode(_pifu_image("a")[0])
    pix = gold["pifu_feature_pixels"]
    occ = p.occupancy(gold["pifu_points"])
    ref = gold["pifu_occupancy"]
    return {"geometry_features_rel": _rel(p.geometry_features[0][:, pix[:, 0], pix[:, 1]].T, gold["pifu_geometry_features"]),
            "colour_features_rel": _rel(p.colour_features[0][:, pix[:, 0], pix[:, 1]].T, gold["pifu_colour_features"]),
            "occupancy_abs": float(np.abs(occ - ref).max()),
            "occupancy_sign_agreement": float(np.mean((occ > 0.5) == (ref > 0.5))),
            "colour_abs": float(np.abs(p.colour(gold["pifu_points"]) - gold["pifu_rgb"]).max())}


def spin_figures(models_dir, gold):
    net = HMR(str(models_dir))
    worst = {"rotmat": 0.0, "betas": 0.0, "camera": 0.0}
    for name in PHOTOS:
        out = net.predict(_spin_image(name), validate=False)
        for key, found in (("rotmat", out.rotmats), ("betas", out.betas), ("camera", out.camera)):
            worst[key] = max(worst[key], _rel(found, gold[f"spin_{key}_{name}"]))
    return worst


def pifu_fails(f):
    """Which of the issue's PIFu criteria a figures dict violates."""
    bad = []
    if not f["geometry_features_rel"] < FEATURE_REL:
        bad.append("geometry features")
    if not f["occupancy_abs"] < OCC_ABS:
        bad.append("occupancy")
    if not f["occupancy_sign_agreement"] >= SIGN_AGREE:
        bad.append("occupancy sign")
    if not (f["colour_features_rel"] < FEATURE_REL and f["colour_abs"] < COLOUR_ABS):
        bad.append("colour")
    return bad


# --- the nets --------------------------------------------------------------------------------------


def test_the_weights_are_the_ones_upstream_ran(exported, prov):
    """Same seeded numbers under the same keys: the digests match those of the upstream nets after loading."""
    _, digests = exported
    assert digests == {"pifu_net_G": prov["pifu"]["pifu_net_G"]["digest"],
                       "pifu_net_C": prov["pifu"]["pifu_net_C"]["digest"],
                       "spin_hmr": prov["spin"]["spin_hmr"]["digest"]}
    assert prov["commits"] == {"PIFu": "f0a9c99ef887e1eb360e865a87aa5f166231980e",
                               "SPIN": "2476c436013055be5cb3905e4e4ecfa86966fac3"}


def test_pifu_matches_upstream(exported, gold):
    f = pifu_figures(exported[0], gold)
    print("PIFu vs upstream:", json.dumps(f))
    assert pifu_fails(f) == [], f
    ref = gold["pifu_occupancy"]
    inside = (np.abs(gold["pifu_points"][:, :2]) <= 1).all(1)
    assert (~inside).sum() > 100 and np.all(ref[~inside] == 0)   # outside the image: 0 in both
    assert 0.2 < np.mean(ref[inside] > 0.5) < 0.8 and ref[inside].std() > 0.05   # not a constant field


def test_spin_matches_upstream(exported, gold):
    f = spin_figures(exported[0], gold)
    print("SPIN vs upstream:", json.dumps(f))
    assert max(f.values()) < SPIN_REL, f
    # the regressor moved well away from its mean parameters (the comparison is not of the means)
    assert np.abs(gold["spin_betas_a"] - gold["spin_mean_shape"]).max() > 0.1


def _perturbed(models_dir, tmp_path, filename, pick):
    """A models folder like ``models_dir`` whose ``filename`` has one weight tensor scaled by 1.01."""
    from onnx import numpy_helper

    out = tmp_path / "perturbed"
    out.mkdir()
    for f in os.listdir(models_dir):
        if f.endswith(".onnx") and f != filename:
            os.symlink(Path(models_dir) / f, out / f)
    model = onnx.load(str(Path(models_dir) / filename))
    inits = [t for t in model.graph.initializer if len(t.dims) >= 2]
    target = pick(inits)
    arr = numpy_helper.to_array(target) * np.float32(1.01)
    target.CopyFrom(numpy_helper.from_array(arr.astype(np.float32), target.name))
    onnx.save(model, str(out / filename))
    return out, target.name


def _named(name):
    return lambda inits: next(t for t in inits if t.name == name)


@pytest.mark.parametrize("filename, pick, breaks", [
    # the filter's last 1x1 conv (no norm after it, so a scale cannot be normalised away)
    ("pifu_geometry_filter.onnx", _named("net.image_filter.l3.weight"),
     {"geometry features", "occupancy", "occupancy sign", "colour"}),
    # a hidden layer of each MLP
    ("pifu_geometry_query.onnx", _named("net.surface_classifier.conv1.weight"), {"occupancy", "occupancy sign"}),
    ("pifu_colour_query.onnx", _named("net.surface_classifier.conv1.weight"), {"colour"}),
])
def test_a_layer_off_by_one_percent_fails_the_pifu_checks(exported, gold, tmp_path, filename, pick, breaks):
    folder, name = _perturbed(exported[0], tmp_path, filename, pick)
    f = pifu_figures(folder, gold)
    print(f"{filename}: '{name}' x 1.01:", json.dumps(f))
    assert set(pifu_fails(f)) >= breaks, f


def test_a_layer_off_by_one_percent_fails_the_spin_check(exported, gold, tmp_path):
    folder, name = _perturbed(exported[0], tmp_path, "hmr.onnx",
                              lambda inits: next(t for t in inits if tuple(t.dims) == (1024, 1024)))  # fc2
    f = spin_figures(folder, gold)
    print(f"hmr.onnx: '{name}' x 1.01:", json.dumps(f))
    assert max(f.values()) > SPIN_REL, f


# --- the crops -------------------------------------------------------------------------------------

PIFU_PIXEL_TOL = 1.5 / 255 * 2   # OpenCV rounds to uint8 (and uses 11-bit weights); ×2 for (x − 0.5) / 0.5
SPIN_PIXEL_TOL = 1.5 / 255       # rounding of the stretch and of the resize to uint8, in [0, 1] units


MASK_AGREE = 0.999   # OpenCV's fixed-point resize reads up to ~0.7/255 low, which moves a few outline pixels


def _pifu_crop_figures(name, box=None):
    """(mask agreement, pixels that disagree farther than 1 px from upstream's outline, max |Δ| of the net input
    where the masks agree, photo)."""
    from scipy.ndimage import binary_dilation, binary_erosion

    photo = load_photo(str(GOLDEN / f"photo_{name}.png"))
    ours, _, m = pifu_mod.pifu_input(photo.rgb, photo.mask, box)
    ref, ref_m = _pifu_image(name)
    ref_b = ref_m > 0.5
    agree = m == ref_b
    outline = binary_dilation(ref_b, np.ones((3, 3), bool)) & ~binary_erosion(ref_b, np.ones((3, 3), bool))
    both = agree[None, None].repeat(3, 1)
    return float(agree.mean()), int((~agree & ~outline).sum()), float(np.abs(ours - ref)[both].max()), photo


def _crop_ok(agree, far, err):
    return agree >= MASK_AGREE and far == 0 and err <= PIFU_PIXEL_TOL


@pytest.mark.parametrize("name", PHOTOS)
def test_pifu_crop_is_the_crop_tools(name):
    agree, far, err, photo = _pifu_crop_figures(name)
    print(f"PIFu crop {name}: mask agreement {agree:.6f} ({far} off the outline), "
          f"max |Δ| where the masks agree {err * 255 / 2:.2f}/255")
    assert _crop_ok(agree, far, err)
    # control: the same crop one pixel off (centre) or two pixels larger fails
    box = pifu_mod.person_box(photo.mask)
    for wrong in (pifu_mod.CropBox(box.cx + 1, box.cy, box.side, clip_x=box.clip_x),
                  pifu_mod.CropBox(box.cx, box.cy, box.side + 2, clip_x=box.clip_x)):
        figures = _pifu_crop_figures(name, wrong)[:3]
        assert not _crop_ok(*figures), (wrong, figures)


def test_pifu_crop_clips_the_width_like_the_tool():
    """Photo a's person stands near the left edge: the tool keeps only the columns within cx of the centre."""
    photo = load_photo(str(GOLDEN / "photo_a.png"))
    box = pifu_mod.person_box(photo.mask)
    assert box.clip_x[0] == 0 and box.clip_x[1] == 2 * box.cx < photo.width
    assert not pifu_mod.clips_person(box, photo.mask)
    wide = np.zeros((100, 300), bool)
    wide[40:60, 20:280] = True   # much wider than 1.138 x its height: the square cuts it
    assert pifu_mod.clips_person(pifu_mod.person_box(wide), wide)


def _spin_crop_error(name, box=None, stretch=True):
    photo = load_photo(str(GOLDEN / f"photo_{name}.png"))
    box = box or hmr_mod.spin_box(photo.mask)
    if stretch:
        ours = hmr_mod.spin_crop(photo.rgb, box)
    else:
        from PIL import Image
        win = hmr_mod._window(photo.rgb, box)
        ours = np.stack([np.asarray(Image.fromarray(np.ascontiguousarray(win[..., c])).resize((224, 224), Image.BILINEAR))
                         for c in range(3)], -1)
    from PIL import Image
    ref = np.asarray(Image.open(GOLDEN / f"spin_crop_{name}.png").convert("RGB"), np.float32) / 255.0
    return float(np.abs(ours - ref).max()), photo


@pytest.mark.parametrize("name", PHOTOS)
def test_spin_crop_is_spins(name, prov):
    err, photo = _spin_crop_error(name)
    print(f"SPIN crop {name}: max |Δ| {err * 255:.2f}/255")
    assert err <= SPIN_PIXEL_TOL
    # the window is SPIN's: centre and scale as the builder passed them to SPIN's crop
    rec = prov["spin"][f"box_{name}"]
    box = hmr_mod.spin_box(photo.mask)
    size = 200 * rec["scale"]
    assert (box.side, box.height) in {(float(int(rec["center"][0] + size / 2) - int(rec["center"][0] - size / 2)),
                                       float(int(rec["center"][1] + size / 2) - int(rec["center"][1] - size / 2)))}
    # controls: no contrast stretch, or PIFu's window instead of SPIN's, fails
    assert _spin_crop_error(name, stretch=False)[0] > SPIN_PIXEL_TOL
    assert _spin_crop_error(name, box=pifu_mod.person_box(photo.mask))[0] > SPIN_PIXEL_TOL

"""Reference nets (random init, fixed seeds) exported to ONNX: onnxruntime matches PyTorch on every output;
the strict checkpoint loader names renamed and reshaped keys."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.oracle
torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

from character_from_photo.inference.learned import registry as registry  # noqa: E402
from character_from_photo.inference.learned.hmr import HMR  # noqa: E402
from character_from_photo.inference.learned.pifu import PIFu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TOOLS = ROOT / "tools"
sys.path.insert(0, str(TOOLS))
import export_learned as E  # noqa: E402
import pifu_nets  # noqa: E402

pytestmark = pytest.mark.slow  # one export of ~25 M parameters per source change (cached in build/)

SEED = 7
REL = 1e-4


def _rel_err(found, expected):
    """max |found − expected| relative to the output's scale (max |expected|)."""
    return float(np.abs(found - expected).max() / max(np.abs(expected).max(), 1e-12))


@pytest.fixture(scope="session")
def nets():
    torch.manual_seed(SEED)
    return {"geometry": E.randomise(E.build_pifu_geometry(), SEED),
            "colour": E.randomise(E.build_pifu_colour(), SEED + 1),
            "hmr": E.randomise(E.build_hmr(seed=SEED), SEED + 2)}


@pytest.fixture(scope="session")
def models_dir(nets):
    """Exported once into build/, reused while the exporter's sources and the seed are unchanged."""
    stamp = hashlib.sha256(str(SEED).encode())
    for name in ("pifu_nets.py", "hmr_net.py", "export_learned.py"):
        stamp.update((TOOLS / name).read_bytes())
    out = ROOT / "build" / "learned_test"
    stamp_file = out / "STAMP"
    if not (stamp_file.is_file() and stamp_file.read_text() == stamp.hexdigest()
            and all((out / s.filename).is_file() for s in registry.LEARNED_MODELS)):
        out.mkdir(parents=True, exist_ok=True)
        E.export_pifu_geometry(nets["geometry"], str(out), f"random seed {SEED}")
        E.export_pifu_colour(nets["colour"], str(out), f"random seed {SEED + 1}")
        E.export_hmr(nets["hmr"], str(out), f"random seed {SEED + 2}")
        stamp_file.write_text(stamp.hexdigest())
    return str(out)


@pytest.fixture(scope="session")
def image():
    rng = np.random.default_rng(11)
    img = rng.uniform(-1, 1, (1, 3, 512, 512)).astype(np.float32)
    img[:, :, :, :100] = 0  # a zeroed background strip, as the masked input has
    return img


@pytest.fixture(scope="session")
def points():
    rng = np.random.default_rng(12)
    return rng.uniform(-1.2, 1.2, (3000, 3)).astype(np.float32)  # some outside [-1, 1]²


@pytest.fixture(scope="session")
def pifu(models_dir, image):
    return PIFu(models_dir).encode(image)


@pytest.fixture(scope="session")
def torch_features(nets, image):
    with torch.no_grad():
        g = nets["geometry"].filter(torch.from_numpy(image))
        c = nets["colour"].filter(torch.from_numpy(image), g)
    return g, c


def test_exported_files_honour_their_contracts(models_dir):
    rows = registry.check_models(models_dir)
    assert [r.ok for r in rows] == [True] * len(rows), [r.message for r in rows]


def test_parameter_counts_match_the_released_nets(nets):
    count = {k: sum(p.numel() for p in n.parameters()) for k, n in nets.items()}
    assert abs(count["geometry"] - 15.6e6) < 0.05e6
    assert abs(count["colour"] - 9.1e6) < 0.1e6
    assert abs(count["hmr"] - 27.0e6) < 0.1e6


def test_geometry_filter_and_query_match_pytorch(nets, pifu, torch_features, points):
    g, _ = torch_features
    assert _rel_err(pifu.geometry_features, g.numpy()) < REL
    with torch.no_grad():
        ref = nets["geometry"].query(g, torch.from_numpy(points.T[None].copy()), pifu_nets.default_calib())[0, 0].numpy()
    found = pifu.occupancy(points)
    assert _rel_err(found, ref) < REL
    outside = (np.abs(points[:, :2]) > 1).any(1)
    assert outside.sum() > 100 and np.all(found[outside] == 0) and np.all(ref[outside] == 0)
    assert ref[~outside].std() > 0.01  # the comparison is not of constants


def test_colour_filter_and_query_match_pytorch(nets, pifu, torch_features, points):
    g, c = torch_features
    assert _rel_err(pifu.colour_features, c.numpy()) < REL
    with torch.no_grad():
        ref = nets["colour"].query(c, torch.from_numpy(points.T[None].copy()), pifu_nets.default_calib())[0].numpy().T
    found = pifu.colour(points)
    assert _rel_err(found, ref) < REL
    assert ref.std() > 0.01


def test_hmr_matches_pytorch(nets, models_dir):
    rng = np.random.default_rng(13)
    img = rng.standard_normal((1, 3, 224, 224)).astype(np.float32)
    with torch.no_grad():
        rot, betas, cam = (t.numpy() for t in nets["hmr"](torch.from_numpy(img)))
    out = HMR(models_dir).predict(img, validate=False)  # random weights: any camera
    assert _rel_err(out.rotmats, rot[0]) < REL
    assert _rel_err(out.betas, betas[0]) < REL
    assert _rel_err(out.camera, cam[0]) < REL
    assert np.abs(betas - nets["hmr"].init_shape.numpy()).max() > 1e-3  # the regressor moved the mean


def test_strict_loader_names_a_renamed_key(nets):
    sd = dict(nets["geometry"].state_dict())
    sd["surface_classifier.conv9.weight"] = sd.pop("surface_classifier.conv3.weight")
    with pytest.raises(E.CheckpointError) as err:
        E.load_checkpoint_strict(pifu_nets.HGPIFuNet(), sd, "net_G")
    msg = str(err.value)
    assert "net_G" in msg and "missing key 'surface_classifier.conv3.weight'" in msg
    assert "unexpected key 'surface_classifier.conv9.weight'" in msg


def test_strict_loader_names_a_reshaped_key(nets):
    sd = dict(nets["hmr"].state_dict())
    sd["decshape.weight"] = torch.zeros(11, 1024)
    with pytest.raises(E.CheckpointError, match=r"'decshape.weight' has shape \(11, 1024\), expected \(10, 1024\)"):
        E.load_checkpoint_strict(E.build_hmr(seed=SEED), sd, "model_checkpoint.pt")


def test_strict_loader_accepts_the_exact_key_set(nets):
    sd = nets["colour"].state_dict()
    net = E.load_checkpoint_strict(pifu_nets.ResBlkPIFuNet(), {"module." + k: v for k, v in sd.items()})
    assert all(torch.equal(net.state_dict()[k], v) for k, v in sd.items())


def test_export_command_reports_a_bad_checkpoint(nets, tmp_path):
    sd = dict(nets["geometry"].state_dict())
    sd["image_filter.conv1.weight"] = sd["image_filter.conv1.weight"][:, :2]
    ckpt = tmp_path / "net_G"
    torch.save(sd, ckpt)
    res = subprocess.run([sys.executable, str(TOOLS / "export_learned.py"), "--pifu-checkpoint", str(ckpt),
                          "--only", "geometry", "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 2
    assert "'image_filter.conv1.weight' has shape (64, 2, 7, 7), expected (64, 3, 7, 7)" in res.stderr
    assert not (tmp_path / "out" / "pifu_geometry_filter.onnx").exists()


def test_export_command_reads_spin_checkpoint_and_mean_params(nets, tmp_path):
    """SPIN's file layout: {'model': state dict, 'optimizer': ...} plus smpl_mean_params.npz (pose as
    144 6-D values, shape 10, cam 3); the exported regressor starts from those means."""
    import hmr_net

    pose, shape, cam = hmr_net.synthetic_mean_params(5)
    np.savez(tmp_path / "smpl_mean_params.npz", pose=pose.astype(np.float64), shape=shape, cam=cam)
    ref = E.randomise(hmr_net.HMR((pose, shape, cam)), 99).eval()
    sd = {k: v for k, v in ref.state_dict().items() if not k.endswith("num_batches_tracked")}  # old PyTorch
    torch.save({"model": sd, "optimizer": {"state": {}, "param_groups": [{"lr": 5e-5}]}}, tmp_path / "model_checkpoint.pt")
    res = subprocess.run([sys.executable, str(TOOLS / "export_learned.py"), "--spin-checkpoint",
                          str(tmp_path / "model_checkpoint.pt"), "--smpl-mean-params", str(tmp_path / "smpl_mean_params.npz"),
                          "--only", "hmr", "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert res.returncode == 0, res.stderr
    img = np.random.default_rng(14).standard_normal((1, 3, 224, 224)).astype(np.float32)
    with torch.no_grad():
        rot, betas, camera = (t.numpy()[0] for t in ref(torch.from_numpy(img)))
    out = HMR(str(tmp_path / "out")).predict(img, validate=False)
    assert _rel_err(out.rotmats, rot) < REL and _rel_err(out.betas, betas) < REL and _rel_err(out.camera, camera) < REL

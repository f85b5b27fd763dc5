"""Export PIFu (geometry + colour) and SPIN's HMR to the ONNX files the learned path loads.

Run outside Blender with the development venv (torch):

    .venv/bin/python tools/export_learned.py --pifu-checkpoint net_G --pifu-colour-checkpoint net_C \
        --spin-checkpoint model_checkpoint.pt --smpl-mean-params smpl_mean_params.npz --out MODELS_DIR

    .venv/bin/python tools/export_learned.py --random-init --seed 0 --out build/learned   # for tests

Each PIFu net becomes a filter graph (image → features, run once) and a query graph (features + points
(1, 3, N), N dynamic → occupancy / rgb). The contract (names, shapes, normalisation, version) is written
into each file's metadata under ``charphoto.contract``; ``inference/learned/registry.py`` checks it.
Checkpoints are read with ``torch.load(weights_only=True)`` (no arbitrary pickles) and loaded with
``load_checkpoint_strict``, which names every renamed, missing, extra or reshaped key.
"""

import argparse
import json
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import hmr_net  # noqa: E402
import pifu_nets  # noqa: E402

OPSET = 17  # GridSample needs >= 16; onnxruntime 1.18 runs opset 17 fully on CPU
CONTRACT_KEY = "charphoto.contract"
CONTRACT_VERSION = 1
PIFU_NORMALISATION = {"range": [0, 1], "subtract": 0.5, "divide": 0.5, "background": "zeroed by the mask",
                      "crop": "PIFu's apps/crop_img.py: square of int(1.138 x bbox height) around the integer bbox "
                              "centre, width clipped to the nearer border, linear resize to 512; mask > 100/255, "
                              "eroded 3x3"}
HMR_NORMALISATION = {"range": [0, 1], "mean": list(hmr_net.IMG_NORM_MEAN), "std": list(hmr_net.IMG_NORM_STD),
                     "crop": "SPIN's utils/imutils.crop: square of 1.2 x the larger bbox side, contrast stretched "
                             "to the crop's min..max, bilinear resize to 224"}
POINT_SPACE = {"space": "PIFu normalised, [-1,1]^3, x right, y up, z towards the camera",
               "calib": [list(r) for r in pifu_nets.CALIB], "projection": "orthographic",
               "depth_feature": "z*(512/2)/200", "outside_image": 0}


class CheckpointError(Exception):
    pass


def load_checkpoint_strict(model, state_dict, source="checkpoint"):
    """Load ``state_dict`` into ``model`` only if every key and shape matches; else name what differs.

    Tolerated: a uniform ``module.`` prefix (DataParallel) and absent BatchNorm ``num_batches_tracked``
    counters (older PyTorch did not save them; inference never reads them).
    """
    if state_dict and all(k.startswith("module.") for k in state_dict):
        state_dict = {k[len("module."):]: v for k, v in state_dict.items()}
    expected = model.state_dict()
    missing = [k for k in expected if k not in state_dict and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in state_dict if k not in expected]
    problems = []
    for k in missing:
        problems.append(f"missing key '{k}'")
    for k in unexpected:
        problems.append(f"unexpected key '{k}'")
    for k, v in state_dict.items():
        if k in expected and tuple(v.shape) != tuple(expected[k].shape):
            problems.append(f"key '{k}' has shape {tuple(v.shape)}, expected {tuple(expected[k].shape)}")
    if problems:
        hint = " (a renamed key shows as one missing and one unexpected)" if missing and unexpected else ""
        shown = "; ".join(problems[:12]) + (f"; … {len(problems) - 12} more" if len(problems) > 12 else "")
        raise CheckpointError(f"{source}: state dict does not match {type(model).__name__}{hint}: {shown}")
    filled = dict(state_dict)
    for k, v in expected.items():
        if k not in filled:  # only num_batches_tracked reaches here
            filled[k] = v
    model.load_state_dict(filled, strict=True)
    return model


def _read(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def build_pifu_geometry(checkpoint=None):
    net = pifu_nets.HGPIFuNet()
    if checkpoint:
        load_checkpoint_strict(net, _read(checkpoint), os.path.basename(checkpoint))
    return net.eval()


def build_pifu_colour(checkpoint=None):
    net = pifu_nets.ResBlkPIFuNet()
    if checkpoint:
        load_checkpoint_strict(net, _read(checkpoint), os.path.basename(checkpoint))
    return net.eval()


def build_hmr(checkpoint=None, mean_params=None, seed=0):
    params = hmr_net.mean_params_from_npz(mean_params) if mean_params else hmr_net.synthetic_mean_params(seed)
    net = hmr_net.HMR(params)
    if checkpoint:
        data = _read(checkpoint)
        sd = data["model"] if isinstance(data, dict) and "model" in data else data
        load_checkpoint_strict(net, sd, os.path.basename(checkpoint))
    return net.eval()


def randomise(net, seed):
    """Deterministic random weights with non-trivial norms (so every layer's numerics matter)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in net.named_parameters():
            if p.dim() > 1:
                fan_in = p[0].numel()
                p.copy_(torch.randn(p.shape, generator=gen) * (1.0 / fan_in) ** 0.5)
            elif "weight" in name:  # norm scales
                p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=gen))
            else:
                p.copy_(0.05 * torch.randn(p.shape, generator=gen))
        for name, b in net.named_buffers():
            if name.endswith("running_mean"):
                b.copy_(0.05 * torch.randn(b.shape, generator=gen))
            elif name.endswith("running_var"):
                b.copy_(1.0 + 0.1 * torch.rand(b.shape, generator=gen))
    return net


def _contract(name, inputs, outputs, **extra):
    return {"name": name, "version": CONTRACT_VERSION,
            "inputs": [{"name": n, "shape": [("N" if d is None else d) for d in s], "dtype": "float32"}
                       for n, s in inputs],
            "outputs": [{"name": n, "shape": [("N" if d is None else d) for d in s], "dtype": "float32"}
                        for n, s in outputs], **extra}


def export_graph(module, args, path, inputs, outputs, contract, dynamic_points=None):
    """Export ``module`` with ``args`` to ``path`` and write ``contract`` into its metadata."""
    import onnx

    dyn = {}
    for n in dynamic_points or ():
        dyn[n] = {2: "N"}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with torch.no_grad():
        torch.onnx.export(module, args, path, input_names=[n for n, _ in inputs],
                          output_names=[n for n, _ in outputs], dynamic_axes=dyn or None,
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
    model = onnx.load(path)
    del model.metadata_props[:]
    entry = model.metadata_props.add()
    entry.key = CONTRACT_KEY
    entry.value = json.dumps(contract, sort_keys=True)
    model.producer_name = "character_from_photo.tools.export_learned"
    onnx.save(model, path)
    return path


def pifu_specs():
    F = pifu_nets.FEATURE_SIDE
    return {
        "pifu_geometry_filter": ((("image", (1, 3, 512, 512)),), (("features", (1, 256, F, F)),)),
        "pifu_geometry_query": ((("features", (1, 256, F, F)), ("points", (1, 3, None))),
                                (("occupancy", (1, 1, None)),)),
        "pifu_colour_filter": ((("image", (1, 3, 512, 512)), ("geometry_features", (1, 256, F, F))),
                               (("features", (1, 512, F, F)),)),
        "pifu_colour_query": ((("features", (1, 512, F, F)), ("points", (1, 3, None))), (("rgb", (1, 3, None)),)),
        "hmr": ((("image", (1, 3, 224, 224)),),
                (("rotmat", (1, 24, 3, 3)), ("betas", (1, 10)), ("camera", (1, 3)))),
    }


def export_pifu_geometry(net, out_dir, source):
    specs = pifu_specs()
    img = torch.zeros(1, 3, 512, 512)
    feats = torch.zeros(1, 256, 128, 128)
    pts = torch.zeros(1, 3, 64)
    paths = []
    ins, outs = specs["pifu_geometry_filter"]
    paths.append(export_graph(pifu_nets.GeometryFilterGraph(net), (img,), os.path.join(out_dir, "pifu_geometry_filter.onnx"),
                              ins, outs, _contract("pifu_geometry_filter", ins, outs, normalisation=PIFU_NORMALISATION,
                                                   source=source, stack="last")))
    ins, outs = specs["pifu_geometry_query"]
    paths.append(export_graph(pifu_nets.GeometryQueryGraph(net), (feats, pts), os.path.join(out_dir, "pifu_geometry_query.onnx"),
                              ins, outs, _contract("pifu_geometry_query", ins, outs, points=POINT_SPACE, iso=0.5,
                                                   bounds=[[-1, -1, -1], [1, 1, 1]], source=source),
                              dynamic_points=("points", "occupancy")))
    return paths


def export_pifu_colour(net, out_dir, source):
    specs = pifu_specs()
    img = torch.zeros(1, 3, 512, 512)
    gfeats = torch.zeros(1, 256, 128, 128)
    feats = torch.zeros(1, 512, 128, 128)
    pts = torch.zeros(1, 3, 64)
    paths = []
    ins, outs = specs["pifu_colour_filter"]
    paths.append(export_graph(pifu_nets.ColourFilterGraph(net), (img, gfeats), os.path.join(out_dir, "pifu_colour_filter.onnx"),
                              ins, outs, _contract("pifu_colour_filter", ins, outs, normalisation=PIFU_NORMALISATION,
                                                   source=source, concat="geometry features first")))
    ins, outs = specs["pifu_colour_query"]
    paths.append(export_graph(pifu_nets.ColourQueryGraph(net), (feats, pts), os.path.join(out_dir, "pifu_colour_query.onnx"),
                              ins, outs, _contract("pifu_colour_query", ins, outs, points=POINT_SPACE,
                                                   rgb="tanh*0.5+0.5 in [0,1]", source=source),
                              dynamic_points=("points", "rgb")))
    return paths


def export_hmr(net, out_dir, source):
    ins, outs = pifu_specs()["hmr"]
    contract = _contract("hmr", ins, outs, normalisation=HMR_NORMALISATION, source=source,
                         rotmat="SMPL 24 joints, global orient first, camera frame x right y down z forward",
                         camera="weak perspective [s, tx, ty]: x_ndc = s*(X+tx), y_ndc = s*(Y+ty) over the crop",
                         focal_length=hmr_net.FOCAL_LENGTH, iterations=3)
    return [export_graph(net, (torch.zeros(1, 3, 224, 224),), os.path.join(out_dir, "hmr.onnx"), ins, outs, contract)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pifu-checkpoint", help="PIFu net_G (geometry) state dict")
    ap.add_argument("--pifu-colour-checkpoint", help="PIFu net_C (colour) state dict")
    ap.add_argument("--spin-checkpoint", help="SPIN model_checkpoint.pt")
    ap.add_argument("--smpl-mean-params", help="SPIN smpl_mean_params.npz")
    ap.add_argument("--random-init", action="store_true", help="random weights (tests, benchmarks)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="+", choices=("geometry", "colour", "hmr"), default=None)
    ap.add_argument("--out", required=True, help="models folder to write")
    a = ap.parse_args(argv)
    which = set(a.only or ("geometry", "colour", "hmr"))
    if not a.random_init:
        needed = {"geometry": a.pifu_checkpoint, "colour": a.pifu_colour_checkpoint, "hmr": a.spin_checkpoint}
        lacking = [k for k in which if not needed[k]]
        if "hmr" in which and not a.smpl_mean_params:
            lacking.append("smpl-mean-params")
        if lacking:
            ap.error("give the checkpoints for " + ", ".join(sorted(lacking)) + " or --random-init")
    torch.manual_seed(a.seed)
    try:
        t0 = time.time()
        if "geometry" in which:
            net = build_pifu_geometry(None if a.random_init else a.pifu_checkpoint)
            if a.random_init:
                randomise(net, a.seed)
            for p in export_pifu_geometry(net, a.out, f"random seed {a.seed}" if a.random_init else os.path.basename(a.pifu_checkpoint)):
                print("wrote", p)
        if "colour" in which:
            net = build_pifu_colour(None if a.random_init else a.pifu_colour_checkpoint)
            if a.random_init:
                randomise(net, a.seed + 1)
            for p in export_pifu_colour(net, a.out, f"random seed {a.seed + 1}" if a.random_init else os.path.basename(a.pifu_colour_checkpoint)):
                print("wrote", p)
        if "hmr" in which:
            net = build_hmr(None if a.random_init else a.spin_checkpoint,
                            None if a.random_init else a.smpl_mean_params, a.seed)
            if a.random_init:
                randomise(net, a.seed + 2)
            for p in export_hmr(net, a.out, f"random seed {a.seed + 2}" if a.random_init else os.path.basename(a.spin_checkpoint)):
                print("wrote", p)
        print(f"done in {time.time() - t0:.1f} s")
    except CheckpointError as err:
        print("error:", err, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

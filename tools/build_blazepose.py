"""Build the shipped BlazePose and face mesh models (assets/blazepose/) from the pinned mediapipe wheel.

    tools/build_blazepose.sh            # creates .venv-blazepose, then runs this script in it
    tools/build_blazepose.sh --check    # rebuild into build/ and compare with the committed files

Steps: get ``mediapipe==0.10.14`` (cp311 manylinux x86_64 wheel) into the wheel cache, check its sha256
against the value pinned below, extract ``pose_landmark_full.tflite`` and ``face_landmark.tflite``, check
their sha256 too, convert each with tf2onnx (opset 17, which onnxruntime 1.18 runs) and write the ONNX file plus
``PROVENANCE.json`` in the format ``asset_files.py`` reads.

The built ONNX file is committed (about 13 MB), so a fresh install, CI and the tests need no tensorflow.
tf2onnx 1.16.1's raw output is NOT byte-stable: its constant/tensor names come from a counter whose
order changes between runs (same nodes and weights). ``canonicalize`` renames them by graph position,
after which two runs give the same sha256; ``--check`` proves it against the committed file.

pose_landmark_full and face_landmark (the 468-point face mesh, for the texture's face alignment) are
converted: tf2onnx 1.16.1 crashes (segfault) on pose_detection.tflite, and selfie_segmentation.tflite needs
the custom Convolution2DTransposeBias op. The person stage finds the person with the landmark model itself
(see inference/photo/person.py); the face crop comes from BlazePose's face landmarks (inference/photo/face_mesh.py).

Runs only inside .venv-blazepose (tensorflow-cpu + tf2onnx, requirements/tools-blazepose.txt); never
imported by the extension.
"""

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT_DIR = os.path.join(ROOT, "assets", "blazepose")
CACHE = os.path.join(os.environ.get("CHARPHOTO_CACHE", os.path.expanduser("~/.cache/charphoto")), "wheels")

PACKAGE = "mediapipe"
VERSION = "0.10.14"
WHEEL = "mediapipe-0.10.14-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl"
WHEEL_SHA256 = "a807328339e7356fda0bb14df12fedbf1d33bdf81649c5f8666b0026b1cc30b4"
OPSET = 17

MODELS = [
    {
        "source_file": "mediapipe/modules/pose_landmark/pose_landmark_full.tflite",
        "source_sha256": "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f",
        "file": "pose_landmark_full.onnx",
        "description": "BlazePose GHUM full landmark model: input 1x256x256x3 RGB [0,1]; outputs "
        "Identity (39x5 landmarks in input pixels, visibility/presence logits), Identity_1 (pose flag, "
        "probability), Identity_2 (256x256 segmentation logits), Identity_3 (64x64x39 heatmaps), "
        "Identity_4 (39x3 world landmarks, metres)",
    },
    {
        "source_file": "mediapipe/modules/face_landmark/face_landmark.tflite",
        "source_sha256": "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814",
        "file": "face_landmark.onnx",
        "description": "MediaPipe face mesh landmark model: input 1x192x192x3 RGB [0,1] (a face crop); outputs "
        "conv2d_21 (468x3 landmarks: x, y in input pixels, z relative depth), conv2d_31 (face presence logit)",
    },
]


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def get_wheel():
    path = os.path.join(CACHE, WHEEL)
    if not os.path.isfile(path):
        os.makedirs(CACHE, exist_ok=True)
        print(f"build_blazepose: downloading {PACKAGE}=={VERSION} into {CACHE}")
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
             "--python-version", "3.11", "--implementation", "cp", "--abi", "cp311",
             "--platform", "manylinux2014_x86_64", "-d", CACHE, f"{PACKAGE}=={VERSION}"],
            check=True,
        )
    got = sha256_file(path)
    if got != WHEEL_SHA256:
        sys.exit(f"build_blazepose: {path} has sha256 {got}, expected {WHEEL_SHA256}: refusing to build")
    return path


def extract(wheel, member, dest_dir, expected_sha):
    with zipfile.ZipFile(wheel) as z:
        data = z.read(member)
    got = hashlib.sha256(data).hexdigest()
    if got != expected_sha:
        sys.exit(f"build_blazepose: {member} in the wheel has sha256 {got}, expected {expected_sha}")
    path = os.path.join(dest_dir, os.path.basename(member))
    with open(path, "wb") as f:
        f.write(data)
    return path


def canonicalize(model):
    """Make the converted graph byte-stable: tf2onnx numbers its constants and intermediate tensors
    from a counter whose order varies between runs (same nodes, same weights, different names and
    initializer order). Rename every internal tensor by the position of the node that makes it, every
    initializer by its first use, and drop value_info (shape hints onnxruntime recomputes)."""
    g = model.graph
    keep = {v.name for v in g.input} | {v.name for v in g.output}
    inits = {t.name: t for t in g.initializer}
    rename = {}
    order = []
    for i, node in enumerate(g.node):
        for name in node.input:
            if name in inits and name not in rename:
                rename[name] = f"const_{len(order)}"
                order.append(inits[name])
        node.name = f"{node.op_type}_{i}"
        for k, name in enumerate(node.output):
            if name and name not in keep:
                rename[name] = f"t{i}_{k}"
    for node in g.node:
        node.input[:] = [rename.get(n, n) for n in node.input]
        node.output[:] = [rename.get(n, n) for n in node.output]
    for t in order:
        t.name = rename[t.name]
    del g.initializer[:]
    g.initializer.extend(order)
    del g.value_info[:]


def convert(tflite_path, onnx_path):
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    import tf2onnx  # only in .venv-blazepose
    import onnx

    model_proto, _ = tf2onnx.convert.from_tflite(tflite_path, opset=OPSET)
    canonicalize(model_proto)
    onnx.checker.check_model(model_proto)
    with open(onnx_path, "wb") as f:
        f.write(model_proto.SerializeToString())
    return f"tf2onnx {tf2onnx.__version__}, opset {OPSET}"


def build(out_dir):
    wheel = get_wheel()
    os.makedirs(out_dir, exist_ok=True)
    files = []
    with tempfile.TemporaryDirectory() as tmp:
        for m in MODELS:
            tfl = extract(wheel, m["source_file"], tmp, m["source_sha256"])
            dst = os.path.join(out_dir, m["file"])
            converter = convert(tfl, dst)
            files.append({
                "file": m["file"],
                "sha256": sha256_file(dst),
                "source_package": PACKAGE,
                "version": VERSION,
                "source_file": m["source_file"],
                "source_sha256": m["source_sha256"],
                "wheel": WHEEL,
                "wheel_sha256": WHEEL_SHA256,
                "licence": "Apache-2.0",
                "converter": converter,
                "description": m["description"],
            })
            print(f"build_blazepose: {m['file']} {files[-1]['sha256']} ({os.path.getsize(dst)} bytes)")
    record = {
        "family": "blazepose",
        "built_by": "tools/build_blazepose.sh (tools/build_blazepose.py in .venv-blazepose)",
        "licence_texts": ["licenses/Apache-2.0.txt", "licenses/NOTICE"],
        "files": files,
    }
    with open(os.path.join(out_dir, "PROVENANCE.json"), "w", encoding="utf-8") as f:
        json.dump(record, f, indent=2)
        f.write("\n")
    return record


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="rebuild into build/blazepose-check and compare checksums with assets/blazepose")
    ap.add_argument("--out", default=OUT_DIR, help="output folder (default assets/blazepose)")
    args = ap.parse_args(argv)
    if not args.check:
        build(args.out)
        return 0
    check_dir = os.path.join(ROOT, "build", "blazepose-check")
    shutil.rmtree(check_dir, ignore_errors=True)
    rebuilt = build(check_dir)
    with open(os.path.join(OUT_DIR, "PROVENANCE.json"), encoding="utf-8") as f:
        committed = {e["file"]: e["sha256"] for e in json.load(f)["files"]}
    bad = [e["file"] for e in rebuilt["files"] if committed.get(e["file"]) != e["sha256"]]
    for e in rebuilt["files"]:
        committed_file = os.path.join(OUT_DIR, e["file"])
        ok = os.path.isfile(committed_file) and sha256_file(committed_file) == e["sha256"]
        if not ok and e["file"] not in bad:
            bad.append(e["file"])
    if bad:
        print(f"build_blazepose --check: rebuilt files differ from assets/blazepose: {', '.join(bad)}")
        return 1
    print("build_blazepose --check: rebuilt files are byte-identical to assets/blazepose")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The models this extension knows, and a check of each one the user has installed.

Learned models are ONNX files in the user's models folder; each carries its contract (names, shapes,
version) in its metadata under ``charphoto.contract``. ``check_models`` reports, per model, whether the
file was found and whether its contract checks out, for the preferences' status list and the pipeline.
"""

import json
import os
import stat
import threading
from dataclasses import dataclass

from ...errors import ModelError
from ..sessions import open_session

CONTRACT_KEY = "charphoto.contract"
CONTRACT_VERSION = 1  # bump together with tools/export_learned.py when a contract changes


@dataclass(frozen=True)
class ModelSpec:
    key: str  # contract name written into the ONNX metadata
    filename: str
    label: str
    inputs: tuple  # ((name, shape with None for free axes), ...)
    outputs: tuple


LEARNED_MODELS = (
    ModelSpec("pifu_geometry_filter", "pifu_geometry_filter.onnx", "PIFu geometry (image encoder)",
              (("image", (1, 3, 512, 512)),), (("features", (1, 256, 128, 128)),)),
    ModelSpec("pifu_geometry_query", "pifu_geometry_query.onnx", "PIFu geometry (surface query)",
              (("features", (1, 256, 128, 128)), ("points", (1, 3, None))), (("occupancy", (1, 1, None)),)),
    ModelSpec("pifu_colour_filter", "pifu_colour_filter.onnx", "PIFu colour (image encoder)",
              (("image", (1, 3, 512, 512)), ("geometry_features", (1, 256, 128, 128))),
              (("features", (1, 512, 128, 128)),)),
    ModelSpec("pifu_colour_query", "pifu_colour_query.onnx", "PIFu colour (colour query)",
              (("features", (1, 512, 128, 128)), ("points", (1, 3, None))), (("rgb", (1, 3, None)),)),
    ModelSpec("hmr", "hmr.onnx", "HMR / SPIN pose and shape regressor",
              (("image", (1, 3, 224, 224)),),
              (("rotmat", (1, 24, 3, 3)), ("betas", (1, 10)), ("camera", (1, 3)))),
)


@dataclass
class ModelStatus:
    spec: ModelSpec
    path: str
    found: bool
    ok: bool
    message: str


def _shape_matches(expected, found):
    if len(expected) != len(found):
        return False
    return all(e is None or not isinstance(f, int) or e == f for e, f in zip(expected, found))


def check_onnx_contract(spec, path):
    """Return '' when ``path`` honours ``spec``, else a message naming the file and what differs."""
    import onnxruntime as ort

    name = os.path.basename(path)
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    try:
        sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types for damaged files
        return f"{name}: not a readable ONNX model ({str(err).splitlines()[0][:200]})"
    return session_contract_problem(spec, sess, name)


def session_contract_problem(spec, sess, name):
    """'' when the loaded session ``sess`` honours ``spec``, else a message naming the file ``name``."""
    meta = sess.get_modelmeta().custom_metadata_map
    contract = meta.get(CONTRACT_KEY)
    if contract is None:
        return f"{name}: no '{CONTRACT_KEY}' metadata; export it with the tools/ export commands"
    try:
        parsed = json.loads(contract)
        contract_name = parsed.get("name")
        version = parsed.get("version")
    except (ValueError, AttributeError):
        return f"{name}: its '{CONTRACT_KEY}' metadata is not valid JSON"
    if contract_name != spec.key:
        return f"{name}: holds contract '{contract_name}', expected '{spec.key}'"
    if version != CONTRACT_VERSION:
        return (f"{name}: contract version {version}, this extension needs version {CONTRACT_VERSION}; "
                "re-export it with tools/export_learned.py")
    for kind, expected, found in (("input", spec.inputs, sess.get_inputs()),
                                  ("output", spec.outputs, sess.get_outputs())):
        found_by_name = {f.name: f for f in found}
        for ename, eshape in expected:
            f = found_by_name.get(ename)
            if f is None:
                return f"{name}: {kind} '{ename}' missing (found {sorted(found_by_name)})"
            if not _shape_matches(eshape, f.shape):
                exp = tuple("N" if e is None else e for e in eshape)
                return f"{name}: {kind} '{ename}' has shape {tuple(f.shape)}, expected {exp}"
            if f.type != "tensor(float)":
                return f"{name}: {kind} '{ename}' is {f.type}, expected tensor(float)"
    return ""


# Contract checks by (path, mtime in ns, size): the preferences' checking thread and the pipeline's worker
# both call check_models, so the dict is only touched under the lock (the check itself runs outside it).
_cache = {}
_cache_lock = threading.Lock()


def file_key(path):
    """(path, mtime in ns, size) of a file, or None when it is not a file: what the caches are keyed by."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (path, st.st_mtime_ns, st.st_size) if stat.S_ISREG(st.st_mode) else None


def check_models(models_dir):
    """Status of every learned model in ``models_dir``; each check cached by the file's mtime and size."""
    rows = []
    for spec in LEARNED_MODELS:
        path = os.path.join(models_dir or "", spec.filename)
        key = file_key(path) if models_dir else None
        if key is None:
            rows.append(ModelStatus(spec, path, False, False, "not found"))
            continue
        with _cache_lock:
            msg = _cache.get(key)
        if msg is None:
            msg = check_onnx_contract(spec, path)
            with _cache_lock:
                _cache[key] = msg
        rows.append(ModelStatus(spec, path, True, not msg, msg or "ok"))
    return rows


SPECS = {s.key: s for s in LEARNED_MODELS}


def open_model(key, models_dir=None, path=None, threads=0):
    """An onnxruntime session for model ``key`` after its contract checks out; ModelError otherwise.

    Give ``models_dir`` (the spec's file name inside it) or an explicit ``path``.
    """
    spec = SPECS[key]
    path = path or os.path.join(models_dir or "", spec.filename)
    if not os.path.isfile(path):
        raise ModelError(f"{spec.label}: '{spec.filename}' not found in the learned models folder "
                         f"({os.path.dirname(path) or 'not set'}); export it with tools/export_learned.py")
    sess = open_session(path, threads, spec.label)  # loaded once: the contract is checked on this session
    msg = session_contract_problem(spec, sess, os.path.basename(path))
    if msg:
        raise ModelError(f"{spec.label}: {msg}")
    return sess


def run_checked(session, feeds, what):
    """Run ``session`` and return its outputs by name; a non-finite output is a ModelError naming it."""
    import numpy as np

    try:
        outs = session.run(None, feeds)
    except Exception as err:  # onnxruntime's own exception types (bad shapes at run time and the like)
        raise ModelError(f"{what}: inference failed ({str(err).splitlines()[0][:300]})") from None
    named = {}
    for meta, value in zip(session.get_outputs(), outs):
        if not np.all(np.isfinite(value)):
            raise ModelError(f"{what}: output '{meta.name}' holds NaN or infinite values; "
                             "the model file is damaged or was exported wrongly")
        named[meta.name] = value
    return named

"""The one way the core opens an onnxruntime session: CPU provider, telemetry off, quiet logs, bounded threads."""

import os
from functools import lru_cache

from ..errors import ModelError


def _runtime():
    try:
        import onnxruntime as ort
    except ImportError as err:  # pragma: no cover - onnxruntime ships with the extension
        raise ModelError(f"onnxruntime is not available ({err}): reinstall the extension.") from None
    fn = getattr(ort, "disable_telemetry_events", None)  # Windows builds only send any; off everywhere
    if fn is not None:
        fn()
    return ort


def session_options(threads=None):
    """SessionOptions with ``threads`` intra-op threads (0/None: onnxruntime's default) and one inter-op thread."""
    ort = _runtime()
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    opts.intra_op_num_threads = int(threads or 0)
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return opts


def open_session(path, threads=None, what="The model"):
    """A CPU InferenceSession of the ONNX file ``path``; a ModelError naming ``what`` when it cannot be loaded."""
    ort = _runtime()
    try:
        return ort.InferenceSession(path, session_options(threads), providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own exception types
        raise ModelError(f"{what}: {os.path.basename(path)} cannot be loaded "
                         f"({str(err).splitlines()[0][:200]})") from None


@lru_cache(maxsize=8)
def shared_session(path, threads=None, what="The model"):
    """:func:`open_session`, built once per (file, threads) and shared: the shipped models, used on every photo."""
    return open_session(path, threads, what)


class CropModel:
    """A shipped image model behind one shared session: a size×size×3 float crop in [0, 1] in, its outputs by name
    out. Subclasses name the file (``MODEL_FILE`` under ``assets/blazepose``), the crop's ``INPUT_SIZE`` and how
    the model is called in messages (``LABEL``)."""

    MODEL_FILE = ""
    INPUT_SIZE = 0
    LABEL = "The model"

    def __init__(self, model_path=None, threads=None):
        from .. import asset_files

        self.model_path = model_path or asset_files.verified_path("blazepose", self.MODEL_FILE)
        self.threads = threads
        self.session = shared_session(self.model_path, threads, self.LABEL)
        self.input_name = self.session.get_inputs()[0].name
        self.output_names = [o.name for o in self.session.get_outputs()]

    def run_raw(self, crop):
        """Raw outputs (name → array) for one crop."""
        import numpy as np

        x = np.ascontiguousarray(crop, dtype=np.float32)
        if x.shape != (self.INPUT_SIZE, self.INPUT_SIZE, 3):
            raise ValueError(f"{self.LABEL} needs a {self.INPUT_SIZE}×{self.INPUT_SIZE}×3 crop, got {x.shape}")
        return dict(zip(self.output_names, self.session.run(self.output_names, {self.input_name: x[None]})))

"""A learned model is read from disk once per job: ``open_model`` checks the contract on the very session the job
then runs (it used to load a second session just for the check, doubling the load time of PIFu's 60 MB nets)."""

import pytest

from character_from_photo.errors import ModelError
from character_from_photo.inference.learned import registry

onnx = pytest.importorskip("onnx")
import onnxruntime as ort  # noqa: E402
import learned_standins as S  # noqa: E402  (tests/fixtures)


@pytest.fixture
def loads(monkeypatch):
    """Counts the sessions onnxruntime builds (the real ones: a subclass that only counts)."""
    made = []
    real = ort.InferenceSession

    class Counting(real):
        def __init__(self, path, *args, **kwargs):
            made.append(str(path))
            super().__init__(path, *args, **kwargs)

    monkeypatch.setattr(ort, "InferenceSession", Counting)
    return made


def test_open_model_loads_each_model_once(tmp_path, loads):
    folder = S.standin_models_dir(str(tmp_path), S.slim_body())
    sess = registry.open_model("pifu_geometry_query", folder)
    assert [i.name for i in sess.get_inputs()] == ["features", "points"]
    assert len(loads) == 1, loads


def test_a_model_breaking_its_contract_is_still_refused(tmp_path, loads):
    S.filter_model(tmp_path / "pifu_geometry_filter.onnx", wrong_size=True)
    with pytest.raises(ModelError, match="input 'image' has shape"):
        registry.open_model("pifu_geometry_filter", str(tmp_path))

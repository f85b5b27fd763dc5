"""The models folder check and the runners' guards: every bad model gives a message naming the file and
what differs (input, expected vs found shape or type), NaN outputs and empty occupancy are clear errors."""

import json
import os

import numpy as np
import pytest

from character_from_photo.errors import ModelError
from character_from_photo.inference.learned import registry as registry
from character_from_photo.inference.learned import isosurface as surface
from character_from_photo.inference.learned.pifu import PIFu

onnx = pytest.importorskip("onnx")
import learned_standins as S  # noqa: E402  (tests/fixtures)


@pytest.fixture(scope="module")
def good_dir(tmp_path_factory):
    return S.standin_models_dir(str(tmp_path_factory.mktemp("models")), S.slim_body())


def _status(folder):
    return {r.spec.key: r for r in registry.check_models(folder)}


def test_a_complete_standin_folder_checks_out(good_dir):
    rows = _status(good_dir)
    assert all(r.found and r.ok for r in rows.values()), {k: r.message for k, r in rows.items()}


def test_missing_files_are_reported_not_found(tmp_path):
    rows = _status(str(tmp_path))
    assert all(not r.found and r.message == "not found" for r in rows.values())
    with pytest.raises(ModelError, match="pifu_geometry_filter.onnx' not found"):
        PIFu(str(tmp_path))


def test_wrong_size_model_names_file_input_and_shapes(tmp_path):
    S.filter_model(tmp_path / "pifu_geometry_filter.onnx", wrong_size=True)
    msg = _status(str(tmp_path))["pifu_geometry_filter"].message
    assert "pifu_geometry_filter.onnx" in msg and "input 'image'" in msg
    assert "(1, 3, 256, 256)" in msg and "expected (1, 3, 512, 512)" in msg
    with pytest.raises(ModelError, match=r"input 'image' has shape \(1, 3, 256, 256\), expected \(1, 3, 512, 512\)"):
        registry.open_model("pifu_geometry_filter", str(tmp_path))


def test_wrong_dtype_model_names_the_type(tmp_path):
    S.filter_model(tmp_path / "pifu_geometry_filter.onnx", wrong_dtype=True)
    msg = _status(str(tmp_path))["pifu_geometry_filter"].message
    assert "pifu_geometry_filter.onnx" in msg and "'image' is tensor(double), expected tensor(float)" in msg


def test_contract_name_and_version_are_checked(tmp_path, good_dir):
    # the colour filter's file put where the geometry filter belongs
    src = onnx.load(os.path.join(good_dir, "pifu_colour_filter.onnx"))
    onnx.save(src, str(tmp_path / "pifu_geometry_filter.onnx"))
    msg = _status(str(tmp_path))["pifu_geometry_filter"].message
    assert "holds contract 'pifu_colour_filter', expected 'pifu_geometry_filter'" in msg
    src = onnx.load(os.path.join(good_dir, "hmr.onnx"))
    for p in src.metadata_props:
        if p.key == registry.CONTRACT_KEY:
            c = json.loads(p.value)
            c["version"] = 0
            p.value = json.dumps(c)
    onnx.save(src, str(tmp_path / "hmr.onnx"))
    assert "contract version 0" in _status(str(tmp_path))["hmr"].message
    del src.metadata_props[:]
    onnx.save(src, str(tmp_path / "hmr.onnx"))
    assert "no 'charphoto.contract' metadata" in _status(str(tmp_path))["hmr"].message


def test_nan_outputs_are_a_model_error_naming_the_output(tmp_path, good_dir):
    paths = {k: os.path.join(good_dir, f"{k}.onnx") for k in registry.SPECS}
    paths["pifu_geometry_query"] = S.capsule_query_model(S.slim_body(), tmp_path / "nan_query.onnx", nan=True)
    pifu = PIFu(paths=paths).encode(np.zeros((1, 3, 512, 512), np.float32))
    with pytest.raises(ModelError, match="output 'occupancy' holds NaN"):
        pifu.occupancy(np.zeros((10, 3), np.float32))


def test_empty_occupancy_is_a_clear_error(tmp_path, good_dir):
    paths = {k: os.path.join(good_dir, f"{k}.onnx") for k in registry.SPECS}
    paths["pifu_geometry_query"] = S.capsule_query_model(S.slim_body(), tmp_path / "empty.onnx", empty=True)
    pifu = PIFu(paths=paths).encode(np.zeros((1, 3, 512, 512), np.float32))
    with pytest.raises(ModelError, match="no surface"):
        surface.extract_surface(pifu.occupancy, 64)


def test_a_damaged_file_is_named(tmp_path):
    (tmp_path / "hmr.onnx").write_bytes(b"not onnx")
    msg = _status(str(tmp_path))["hmr"].message
    assert msg.startswith("hmr.onnx: not a readable ONNX model")

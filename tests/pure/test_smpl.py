"""SMPL from the synthetic official-format file: parity with the smplx reference and the loader's refusals."""

import pickletools

import numpy as np
import pytest

from character_from_photo.errors import ModelError
from character_from_photo.rigging.body import skinning, smpl
from character_from_photo.geometry.rotations import rodrigues

import synthetic_smpl


@pytest.fixture(scope="session")
def smpl_file(repo_root):
    return synthetic_smpl.cached_smpl(repo_root / "build" / "test-fixtures")


@pytest.fixture(scope="session")
def model(smpl_file):
    return smpl.SMPLModel.load(smpl_file[0])


def test_loader_keeps_the_arrays(model, smpl_file):
    _, arrays = smpl_file
    assert model.faces.dtype == np.int32 and model.faces.shape == (13776, 3)
    np.testing.assert_array_equal(model.faces, arrays["f"])
    np.testing.assert_array_equal(model.shapedirs, arrays["shapedirs"])   # from the chumpy object
    np.testing.assert_array_equal(model.J_regressor, arrays["J_regressor"])  # from the sparse matrix
    np.testing.assert_array_equal(model.posedirs, arrays["posedirs"])
    assert list(model.parents) == synthetic_smpl.PARENTS


@pytest.mark.oracle
def test_forward_matches_smplx(model, smpl_file):
    torch = pytest.importorskip("torch")
    smplx = pytest.importorskip("smplx")
    from smplx.utils import Struct

    _, arrays = smpl_file
    ref = smplx.SMPL(model_path="", data_struct=Struct(**arrays), dtype=torch.float64, batch_size=4)
    rng = np.random.default_rng(7)
    betas = rng.normal(0, 1.5, (4, 10))
    pose = rng.normal(0, 0.6, (4, 24, 3))
    transl = rng.normal(0, 0.5, (4, 3))
    with torch.no_grad():
        out = ref(betas=torch.tensor(betas), global_orient=torch.tensor(pose[:, 0]),
                  body_pose=torch.tensor(pose[:, 1:].reshape(4, 69)), transl=torch.tensor(transl))
    ref_v, ref_j = out.vertices.numpy(), out.joints.numpy()[:, :24]
    for b in range(4):  # one shape per call (the base class takes one shape), poses batched below
        ours = model.forward(betas[b], rodrigues(pose[b]), transl[b])
        assert np.abs(ours.verts - ref_v[b]).max() < 1e-5
        assert np.abs(ours.joints - ref_j[b]).max() < 1e-5
    # the pose blend shapes matter at this scale (the check would catch their absence)
    no_pb = skinning.lbs(*model.shaped(betas[0])[:1], model.weights,
                         model.forward(betas[0], rodrigues(pose[0]), transl[0]).transforms)
    assert np.abs(no_pb - ref_v[0]).max() > 1e-3
    aa = model.forward_axis_angle(betas[1], pose[1].reshape(72), transl[1])
    assert np.abs(aa.verts - ref_v[1]).max() < 1e-5


def test_npz_round_trip(model, tmp_path):
    path = tmp_path / "smpl.npz"
    np.savez(path, **model.to_arrays())
    again = smpl.SMPLModel.load(path)
    beta = np.linspace(-1, 1, 10)
    R = rodrigues(np.random.default_rng(1).normal(0, 0.4, (24, 3)))
    np.testing.assert_allclose(again.forward(beta, R).verts, model.forward(beta, R).verts, atol=1e-12)


@pytest.mark.parametrize("writer, words", [
    (synthetic_smpl.write_smplx_like, "SMPL-X"),
    (synthetic_smpl.write_smplh_like, "SMPL-H"),
    (synthetic_smpl.write_not_smpl, "not an SMPL model"),
])
def test_wrong_family_is_refused(tmp_path, writer, words):
    path = writer(tmp_path / "model.pkl")
    with pytest.raises(ModelError, match=words):
        smpl.SMPLModel.load(path)


def test_garbage_and_missing_files(tmp_path):
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"this is not a pickle at all")
    with pytest.raises(ModelError, match="not a readable pickle"):
        smpl.SMPLModel.load(bad)
    with pytest.raises(ModelError, match="does not exist"):
        smpl.SMPLModel.load(tmp_path / "nope.pkl")
    obj_npz = tmp_path / "obj.npz"
    np.savez(obj_npz, v_template=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelError, match="Python objects"):
        smpl.SMPLModel.load(obj_npz)


@pytest.mark.parametrize("how", ["os.system", "eval", "chumpy"])
def test_malicious_pickle_never_runs(tmp_path, how):
    marker = tmp_path / "PWNED"
    path = synthetic_smpl.write_malicious(tmp_path / "evil.pkl", marker, how)
    # the payload really is in the file: a global a plain unpickler would import and call
    names = {str(arg) for op, arg, _ in pickletools.genops(path.read_bytes()) if op.name == "GLOBAL"}
    assert names & {"posix system", "__builtin__ eval"}
    with pytest.raises(ModelError, match="not loaded"):
        smpl.SMPLModel.load(path)
    assert not marker.exists()


def test_convert_tool_writes_a_plain_npz(smpl_file, model, tmp_path, repo_root):
    import importlib.util

    spec = importlib.util.spec_from_file_location("convert_smpl", repo_root / "tools" / "convert_smpl.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = tool.convert(smpl_file[0], tmp_path / "smpl.npz")
    with np.load(out, allow_pickle=False) as z:
        assert {"v_template", "f", "weights", "posedirs", "shapedirs", "J_regressor", "kintree_table"} <= set(z.files)
    R = rodrigues(np.random.default_rng(3).normal(0, 0.4, (24, 3)))
    np.testing.assert_allclose(smpl.SMPLModel.load(out).forward(np.ones(10), R).verts,
                               model.forward(np.ones(10), R).verts, atol=1e-12)
    assert tool.main([str(tmp_path / "missing.pkl")]) == 1  # one clear line, no traceback


# --- the allow-list: exactly the globals the official files name -------------------------------------------


def _globals_in(data):
    return {tuple(str(arg).split(" ", 1)) for op, arg, _ in pickletools.genops(data)
            if op.name in ("GLOBAL", "STACK_GLOBAL")}


def test_allow_list_is_the_documented_globals(smpl_file):
    """The allow-list is the globals written down from the SMPL package's save_model (protocol 2 under Python 2)
    plus the documented variants, nothing else; a file written that way names exactly the official ones."""
    allowed = set(smpl._allowed_globals())
    assert allowed == set(smpl.OFFICIAL_GLOBALS) | set(smpl.VARIANT_GLOBALS)
    assert not set(smpl.OFFICIAL_GLOBALS) & set(smpl.VARIANT_GLOBALS)
    assert _globals_in(smpl_file[0].read_bytes()) == set(smpl.OFFICIAL_GLOBALS)


@pytest.mark.parametrize("name", sorted(set(smpl.OFFICIAL_GLOBALS) | set(smpl.VARIANT_GLOBALS)))
def test_each_documented_global_is_admitted(name):
    from character_from_photo.rigging.body.safe_pickle import RestrictedUnpickler
    import io

    found = RestrictedUnpickler(io.BytesIO(b""), smpl._allowed_globals(), "SMPL model file").find_class(*name)
    assert found is not None and not (callable(found) and getattr(found, "__module__", "") in ("os", "posix", "subprocess"))


@pytest.mark.parametrize("name", [
    ("chumpy.ch", "MatVecMult"), ("chumpy.reordering", "Select"), ("chumpy", "Ch"),   # other chumpy classes
    ("scipy.sparse.csr", "csr_matrix"), ("scipy.sparse", "csc_matrix"), ("scipy.sparse.coo", "coo_matrix"),
    ("numpy", "load"), ("numpy.core.multiarray", "frombuffer"), ("numpy.lib.npyio", "load"),
    ("__builtin__", "frozenset"), ("__builtin__", "getattr"), ("builtins", "eval"), ("__builtin__", "apply"),
    ("copy_reg", "__newobj__"), ("posix", "system"), ("subprocess", "Popen"), ("pickle", "loads"),
])
def test_any_other_global_is_refused(name):
    """A pickle naming any global outside the list is refused before the name is imported."""
    from character_from_photo.rigging.body.safe_pickle import restricted_loads

    data = b"\x80\x02c" + f"{name[0]}\n{name[1]}\n".encode() + b"."
    assert _globals_in(data) == {name}
    with pytest.raises(ModelError, match="not loaded"):
        restricted_loads(data, smpl._allowed_globals(), "SMPL model file")

"""The restricted unpickler: tensors and arrays load, nothing else runs."""

from __future__ import annotations

import pickle
import subprocess
import sys
import types
import warnings

import numpy as np
import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.io.adapters import read_foreign
from vdrive_eval.io.adapters.safe_pickle import InertObject, load_pickle

TOK = "0123456789abcdef0123456789abcdef"
STRAIGHT = [[0.0, 2.0 * (k + 1)] for k in range(6)]

#: set by _Payload if it ever runs.
RAN: list[str] = []


def _record(what: str) -> str:
    RAN.append(what)
    return what


class _Payload:
    """An object whose unpickling calls a function: what a malicious pickle does."""

    def __reduce__(self):
        return (_record, ("payload ran",))


def test_foreign_callable_refused_and_not_run(tmp_path):
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({TOK: _Payload()}))
    RAN.clear()
    with pytest.raises(InputError) as err:
        load_pickle(path)
    assert RAN == []
    message = str(err.value)
    assert message.startswith(f"{path}: the pickle names ")
    assert f"{__name__}._record" in message and "--trust-pickle" in message


@pytest.mark.parametrize("target", [eval, getattr, __import__], ids=lambda f: f.__name__)
def test_builtin_callables_refused(tmp_path, target):
    path = tmp_path / "evil.pkl"
    # (eval, ("x",)) and friends, written the way a hostile file would be
    payload = type("P", (), {"__reduce__": lambda self: (target, ("x",) if target is not getattr else (1, "real"))})
    path.write_bytes(pickle.dumps(payload()))
    with pytest.raises(InputError, match=rf"names builtins\.{target.__name__}, "):
        load_pickle(path)


def test_trust_pickle_loads_anything(tmp_path):
    path = tmp_path / "obj.pkl"
    path.write_bytes(pickle.dumps({TOK: _Payload()}))
    RAN.clear()
    assert load_pickle(path, trust=True) == {TOK: "payload ran"}
    assert RAN == ["payload ran"]


def test_trusted_missing_module_is_input_error(tmp_path):
    path = tmp_path / "obj.pkl"
    path.write_bytes(b"\x80\x02cno_such_module_xyz\nThing\nq\x00)\x81q\x01.")
    with pytest.raises(InputError, match="needs module 'no_such_module_xyz', which is not installed"):
        load_pickle(path, trust=True)


def test_numpy_scalars_and_arrays_all_protocols(tmp_path):
    obj = {"a": np.arange(6.0).reshape(3, 2), "s": np.float32(1.5), "i": np.int64(3), "b": b"raw",
           "n": np.array([1, 2], dtype=np.int16)}
    for protocol in range(0, pickle.HIGHEST_PROTOCOL + 1):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(obj, protocol=protocol))
        back = load_pickle(path)
        np.testing.assert_array_equal(back["a"], obj["a"])
        assert back["s"] == np.float32(1.5) and back["i"] == 3 and back["b"] == b"raw"
        assert back["n"].dtype == np.int16


def test_numpy1_module_names(tmp_path):
    # GPT-Driver's pickles were written under numpy 1, whose reconstructor lives in numpy.core
    data = pickle.dumps({TOK: np.array(STRAIGHT)}, protocol=2)
    assert b"numpy._core.multiarray" in data
    path = tmp_path / "gpt.pkl"
    path.write_bytes(data.replace(b"numpy._core.multiarray", b"numpy.core.multiarray"))
    assert read_foreign(path, "gpt-driver")["predictions"][TOK]["trajectory"] == STRAIGHT


def test_gpt_driver_without_torch(tmp_path, monkeypatch):
    path = tmp_path / "gpt.pkl"
    path.write_bytes(pickle.dumps({TOK: np.array(STRAIGHT)}))
    monkeypatch.setitem(sys.modules, "torch", None)  # any `import torch` now fails
    assert read_foreign(path, "gpt-driver")["predictions"][TOK]["trajectory"] == STRAIGHT


def test_tensor_pickle_reads_without_torch(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    path = tmp_path / "results.pkl"
    traj = torch.tensor([STRAIGHT], dtype=torch.float32)
    path.write_bytes(pickle.dumps({"bbox_results": [{"token": TOK, "planning_traj": traj}]}, protocol=2))
    monkeypatch.setitem(sys.modules, "torch", None)  # any `import torch` now fails
    assert read_foreign(path, "uniad")["predictions"][TOK]["trajectory"] == STRAIGHT
    with pytest.raises(InputError, match=r"results.pkl: the pickle needs module .torch., which is not installed"):
        read_foreign(path, "uniad", trust_pickle=True)


def test_trusted_tensor_pickle_gives_tensors(tmp_path):
    torch = pytest.importorskip("torch")
    path = tmp_path / "results.pkl"
    path.write_bytes(pickle.dumps({"t": torch.tensor([STRAIGHT])}, protocol=2))
    assert isinstance(load_pickle(path, trust=True)["t"], torch.Tensor)
    assert isinstance(load_pickle(path)["t"], np.ndarray)


def _torch_cases():
    torch = pytest.importorskip("torch")
    base = torch.arange(24, dtype=torch.float64).reshape(2, 3, 4)
    return {
        "float32": torch.rand(1, 6, 2),
        "float64-view-with-offset": base[1:, 1:],
        "transposed": base.transpose(0, 2),
        "expanded-stride-0": torch.tensor([1.5, -2.0]).expand(3, 2),
        "scalar": torch.tensor(3.25),
        "empty": torch.zeros(0, 6, 2),
        "float16": torch.tensor([0.5, -1.25], dtype=torch.float16),
        "bfloat16": torch.tensor([0.5, -1.25, 3.0e38], dtype=torch.bfloat16),
        "int64": torch.arange(-3, 3),
        "int32": torch.tensor([[1, 2], [3, -4]], dtype=torch.int32),
        "int16": torch.tensor([7, -8], dtype=torch.int16),
        "int8": torch.tensor([-128, 127], dtype=torch.int8),
        "uint8": torch.tensor([0, 255], dtype=torch.uint8),
        "bool": torch.tensor([True, False, True]),
    }


@pytest.mark.parametrize("case", ["float32", "float64-view-with-offset", "transposed", "expanded-stride-0", "scalar",
                                  "empty", "float16", "bfloat16", "int64", "int32", "int16", "int8", "uint8", "bool"])
@pytest.mark.parametrize("protocol", [2, pickle.HIGHEST_PROTOCOL])
def test_tensors_read_as_numpy_match_torch(tmp_path, case, protocol):
    """Cross-check: our storage parser and stride rebuild against torch's own loader."""
    tensor = _torch_cases()[case]
    path = tmp_path / "t.pkl"
    path.write_bytes(pickle.dumps({"t": tensor}, protocol=protocol))
    ours = load_pickle(path)["t"]
    theirs = load_pickle(path, trust=True)["t"]
    want = theirs.float().numpy() if case == "bfloat16" else theirs.numpy()
    assert isinstance(ours, np.ndarray) and ours.shape == tuple(tensor.shape)
    assert ours.dtype == want.dtype
    np.testing.assert_array_equal(ours, want)


def test_core_does_not_import_torch():
    code = ("import sys, vdrive_eval.cli, vdrive_eval.io.adapters, vdrive_eval.commands.convert; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.fixture
def fake_mmdet3d(monkeypatch):
    """A stand-in mmdet3d box class, registered where UniAD's pickles say it lives."""
    modname = "mmdet3d.core.bbox.structures.lidar_box3d"

    class LiDARInstance3DBoxes:
        def __init__(self, tensor):
            self.tensor = tensor
            self.box_dim = 9

    LiDARInstance3DBoxes.__module__ = modname
    LiDARInstance3DBoxes.__qualname__ = "LiDARInstance3DBoxes"
    parts = modname.split(".")
    for i in range(1, len(parts) + 1):  # pickle imports every parent package
        monkeypatch.setitem(sys.modules, ".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    sys.modules[modname].LiDARInstance3DBoxes = LiDARInstance3DBoxes
    return LiDARInstance3DBoxes


def test_uniad_box_objects_load_inert(tmp_path, fake_mmdet3d, monkeypatch):
    torch = pytest.importorskip("torch")
    boxes = fake_mmdet3d(torch.zeros(3, 9))
    results = {"bbox_results": [{"token": TOK, "boxes_3d": boxes, "planning_traj": torch.tensor([STRAIGHT])}]}
    path = tmp_path / "results.pkl"
    path.write_bytes(pickle.dumps(results, protocol=2))
    monkeypatch.delitem(sys.modules, "mmdet3d.core.bbox.structures.lidar_box3d")  # as on a user's machine
    loaded = load_pickle(path)
    stand_in = loaded["bbox_results"][0]["boxes_3d"]
    assert isinstance(stand_in, InertObject)
    assert stand_in.cls_name == "mmdet3d.core.bbox.structures.lidar_box3d.LiDARInstance3DBoxes"
    assert stand_in.state["box_dim"] == 9 and tuple(stand_in.state["tensor"].shape) == (3, 9)
    assert read_foreign(path, "uniad")["predictions"][TOK]["trajectory"] == STRAIGHT


def test_inert_object_where_trajectory_expected(tmp_path, fake_mmdet3d):
    path = tmp_path / "results.pkl"
    path.write_bytes(pickle.dumps({"bbox_results": [{"token": TOK, "planning_traj": fake_mmdet3d(None)}]}))
    with pytest.raises(InputError, match=r"field 'planning_traj': has type mmdet3d\..*LiDARInstance3DBoxes, expected an array"):
        read_foreign(path, "uniad")


def test_cuda_saved_storage_reads(tmp_path):
    """A tensor pickled on a GPU names location 'cuda:0' in its storage blob; it still reads."""
    torch = pytest.importorskip("torch")
    from vdrive_eval.io.adapters.safe_pickle import read_legacy_storage

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TypedStorage is deprecated, yet it is what pickle writes
        _, (blob,) = torch.tensor([1.0, 2.0]).storage().__reduce__()
    cpu, cuda = b"X\x03\x00\x00\x00cpu", b"X\x06\x00\x00\x00cuda:0"  # BINUNICODE location tags
    assert blob.count(cpu) == 1
    np.testing.assert_array_equal(read_legacy_storage(blob.replace(cpu, cuda)), np.array([1.0, 2.0], np.float32))


def test_corrupt_storage_blob(tmp_path):
    torch = pytest.importorskip("torch")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, (blob,) = torch.tensor([1.0, 2.0]).storage().__reduce__()
    fake = pickle.dumps({"t": _Blob(blob[:-3])}, protocol=2)
    path = tmp_path / "t.pkl"
    path.write_bytes(fake)
    with pytest.raises(InputError, match=r"t.pkl: cannot read a tensor storage \(truncated tensor storage\)"):
        load_pickle(path)


class _Blob:
    """Pickles as torch.storage._load_from_bytes(blob), as a tensor's storage does."""

    def __init__(self, blob):
        self.blob = blob

    def __reduce__(self):
        import torch.storage

        return (torch.storage._load_from_bytes, (self.blob,))

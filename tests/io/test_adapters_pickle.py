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


def test_tensor_pickle_without_torch_is_clear(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    path = tmp_path / "results.pkl"
    path.write_bytes(pickle.dumps({"bbox_results": [{"token": TOK, "planning_traj": torch.tensor([STRAIGHT])}]}))
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(InputError, match=r"results.pkl: holds torch tensors .*needs PyTorch, which is not installed"):
        read_foreign(path, "uniad")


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


def test_cuda_saved_storage_lands_on_cpu(tmp_path):
    """A tensor pickled on a GPU names location 'cuda:0' inside; it must load on a CPU machine."""
    torch = pytest.importorskip("torch")
    from vdrive_eval.io.adapters.safe_pickle import _storage_loader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # TypedStorage is deprecated, yet it is what pickle writes
        _, (blob,) = torch.tensor([1.0, 2.0]).storage().__reduce__()
    cpu, cuda = b"X\x03\x00\x00\x00cpu", b"X\x06\x00\x00\x00cuda:0"  # BINUNICODE location tags
    assert blob.count(cpu) == 1
    loaded = _storage_loader(tmp_path, weights_only=True)(blob.replace(cpu, cuda))
    assert loaded.device.type == "cpu" and loaded.tolist() == [1.0, 2.0]

"""Load other planners' pickles without running the code a pickle can name.

A pickle is a program: every class or function it names is imported and called on load. The
files that planners write (UniAD's ``results.pkl``, VAD's ``results_nusc.pkl``, GPT-Driver's
``{token: ndarray}``) need only a handful of those, so :func:`load_pickle` admits exactly these:

- plain containers: ``collections.OrderedDict``, ``set``, ``frozenset``, ``complex``, ``bytearray``
  and ``_codecs.encode`` (how protocol 2 stores ``bytes``);
- numpy arrays and scalars (``_reconstruct``, ``_frombuffer``, ``scalar``, ``ndarray``, ``dtype``,
  under both ``numpy.core`` (numpy 1) and ``numpy._core`` (numpy 2));
- torch tensors (``torch._utils._rebuild_tensor_v2``, ``torch.Size``, storage classes, dtypes).
  A pickled storage is a nested ``torch.save`` blob that torch itself reopens with
  ``weights_only=False``; we reopen it with ``torch.load(..., weights_only=True,
  map_location="cpu")`` instead, so CUDA tensors load on a CPU-only machine. torch is imported
  only when the pickle names one of these, with an InputError if it is not installed;
- mmdet3d box classes (``mmdet3d.core.bbox.structures.*`` and ``mmdet3d.structures.*``), which
  UniAD's per-sample results carry beside the plan: they load as :class:`InertObject` stand-ins
  that keep their state and never import or call mmdet3d.

Anything else is an InputError naming the class; ``trust=True`` (``--trust-pickle``) loads the file
with the ordinary unpickler instead, which runs whatever the file names.
"""

from __future__ import annotations

import importlib
import io
import os
import pickle
from pathlib import Path
from typing import Any, Callable

from vdrive_eval.errors import InputError, input_error

#: plain Python objects a planner's pickle may hold, looked up as (module, name).
_BUILTINS = {
    ("collections", "OrderedDict"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("builtins", "bytearray"),
    ("_codecs", "encode"),
}

#: numpy reconstructors: (name, [modules it lives in under numpy 2, numpy 1]).
_NUMPY = {
    "_reconstruct": ("numpy._core.multiarray", "numpy.core.multiarray"),
    "scalar": ("numpy._core.multiarray", "numpy.core.multiarray"),
    "_frombuffer": ("numpy._core.numeric", "numpy.core.numeric"),
}
_NUMPY_TOP = {"ndarray", "dtype"}

_TORCH_STORAGES = {
    f"{kind}Storage"
    for kind in ("Float", "Double", "Half", "BFloat16", "Long", "Int", "Short", "Char", "Byte", "Bool")
}
_TORCH_DTYPES = {
    "float16", "float32", "float64", "bfloat16", "half", "float", "double",
    "int8", "int16", "int32", "int64", "uint8", "bool", "long", "int",
}
_TORCH = (
    {("torch._utils", n) for n in ("_rebuild_tensor", "_rebuild_tensor_v2", "_rebuild_parameter")}
    | {("torch", n) for n in _TORCH_STORAGES | _TORCH_DTYPES | {"Size", "device"}}
    | {("torch.storage", n) for n in ("TypedStorage", "UntypedStorage", "_TypedStorage", "_UntypedStorage")}
)

#: module prefixes whose classes load as inert stand-ins (UniAD's box results).
_INERT_PREFIXES = ("mmdet3d.core.bbox.structures.", "mmdet3d.structures.")


class InertObject:
    """Stand-in for an object whose class is never imported; keeps constructor args and state.

    ``cls_name`` on the subclass holds the original ``module.Class``.
    """

    cls_name = "?"

    def __new__(cls, *args: Any, **kwargs: Any):
        obj = object.__new__(cls)
        obj.args = args
        obj.state = None
        return obj

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        self.state = state

    def __repr__(self) -> str:
        return f"<{self.cls_name} (not loaded)>"


_INERT_CLASSES: dict[str, type] = {}


def _inert_class(module: str, name: str) -> type:
    full = f"{module}.{name}"
    if full not in _INERT_CLASSES:
        _INERT_CLASSES[full] = type(name, (InertObject,), {"cls_name": full})
    return _INERT_CLASSES[full]


def _import_torch(path: Path, what: str):
    try:
        import torch
    except ImportError:
        raise input_error(
            f"holds torch tensors ({what}); reading it needs PyTorch, which is not installed "
            "(pip install torch, or pip install 'vdrive-eval[model]')",
            path,
        ) from None
    return torch


def _storage_loader(path: Path, weights_only: bool) -> Callable[[bytes], Any]:
    """Replacement for ``torch.storage._load_from_bytes``: CPU, and weights-only unless trusted."""

    def load_from_bytes(data: bytes) -> Any:
        torch = _import_torch(path, "torch.storage._load_from_bytes")
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=weights_only)

    return load_from_bytes


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, fh, path: Path) -> None:
        super().__init__(fh)
        self.path = path

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _BUILTINS:
            return getattr(importlib.import_module(module), name)
        if name in _NUMPY and module in _NUMPY[name]:
            for candidate in _NUMPY[name]:
                try:
                    return getattr(importlib.import_module(candidate), name)
                except (ImportError, AttributeError):
                    continue
        if module == "numpy" and name in _NUMPY_TOP:
            import numpy

            return getattr(numpy, name)
        if (module, name) == ("torch.storage", "_load_from_bytes"):
            _import_torch(self.path, f"{module}.{name}")
            return _storage_loader(self.path, weights_only=True)
        if (module, name) in _TORCH:
            torch = _import_torch(self.path, f"{module}.{name}")
            return getattr(importlib.import_module(module), name) if module != "torch" else getattr(torch, name)
        if module.startswith(_INERT_PREFIXES):
            return _inert_class(module, name)
        raise input_error(
            f"the pickle names {module}.{name}, which vdrive-eval does not load from a pickle it "
            "cannot trust (loading it could run arbitrary code); if you trust this file, pass "
            "--trust-pickle",
            self.path,
        )


class _TrustingUnpickler(pickle.Unpickler):
    """The ordinary unpickler, except that torch storages land on the CPU."""

    def __init__(self, fh, path: Path) -> None:
        super().__init__(fh)
        self.path = path

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("torch.storage", "_load_from_bytes"):
            _import_torch(self.path, f"{module}.{name}")
            return _storage_loader(self.path, weights_only=False)
        return super().find_class(module, name)


def load_pickle(path: str | os.PathLike, trust: bool = False) -> Any:
    """Unpickle ``path`` with the restricted loader (or the ordinary one when ``trust``).

    Raises InputError naming the file for a class outside the allow-list, a missing module
    (trusted mode), a missing torch, or a corrupt file.
    """
    path = Path(path)
    if not path.exists():
        raise input_error("file not found", path)
    if path.is_dir():
        raise input_error("is a folder, expected a pickle file", path)
    unpickler = _TrustingUnpickler if trust else _RestrictedUnpickler
    with path.open("rb") as fh:
        try:
            return unpickler(fh, path).load()
        except InputError:
            raise
        except ModuleNotFoundError as exc:
            raise input_error(f"the pickle needs module '{exc.name}', which is not installed", path) from None
        except Exception as exc:  # a corrupt or truncated pickle raises many kinds of error
            raise input_error(f"cannot read the pickle: {type(exc).__name__}: {exc}", path) from None

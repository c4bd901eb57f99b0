"""Shared test fixtures."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def shared_path(*parts: str) -> Path:
    """Path into ../shared, skipping the test with the reason when it is absent (a user's clone)."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} not present (../shared is only beside CI's clone)")
    return path

#: our own reference data (inputs plus the values the original planners' code computed on them),
#: copied from ../shared/data so that every user's test run checks them, not only CI's
DATA = REPO / "tests" / "data"


def data_path(*parts: str) -> Path:
    """Path into ``tests/data`` (always present in a clone)."""
    path = DATA.joinpath(*parts)
    assert path.exists(), f"{path} missing from the checkout"
    return path


def load_script(path: Path, name: str | None = None, register: bool = False) -> ModuleType:
    """The module of a script that is not in a package (``benchmarks/*.py``, ``reports/*.py``), executed
    once per call; ``register``: put it in ``sys.modules`` first (a dataclass in it needs that)."""
    name = name or path.stem
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules.setdefault(name, module)
    spec.loader.exec_module(module)
    return module

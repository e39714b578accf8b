"""Shared fixtures: paths of the repository and a loader for the paper's systems."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper"
SERVICES = ROOT / "services"


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Expanded SSP archives go to a cache of the test session's own (0700), not to the user's."""
    os.environ.setdefault("COSIM_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))


def paper_system(case: str, *overrides: str):
    """The validated system of examples/paper/<case>.toml, with ``--set`` style overrides."""
    from cosim_bus.config import load_system

    return load_system(PAPER / f"{case}.toml", list(overrides))


def load_script(path: Path, name: str) -> ModuleType:
    """Import a script of examples/ or bench/ (not a package) from its path, leaving no bytecode in the
    repository; its folder is importable while it loads, as when it runs as a script."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    dont_write, sys.dont_write_bytecode = sys.dont_write_bytecode, True
    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
        sys.dont_write_bytecode = dont_write
    return module

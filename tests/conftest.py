"""Shared fixtures: paths of the repository and a loader for the paper's systems."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "paper"
SERVICES = ROOT / "services"


@pytest.fixture
def root() -> Path:
    return ROOT


def paper_system(case: str, *overrides: str):
    """The validated system of examples/paper/<case>.toml, with ``--set`` style overrides."""
    from cosim_bus.config import load_system

    return load_system(PAPER / f"{case}.toml", list(overrides))

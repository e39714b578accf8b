"""Every junction example's system file conforms to schemas/system.schema.json, loads, and compiles at the
handshake into the structure its comments describe."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from cosim_bus.config import load_system
from cosim_bus.runtime.local import memory_coordinator

from ..protocol.test_schemas import conform
from .conftest import EXAMPLES

FILES = sorted(p for d in ("electric", "mechanical", "refrigeration", "scale") for p in (EXAMPLES / d).glob("*.toml"))
STRUCTURE = {  # file: (boundary variables, {constraint: index})
    "electric/scalar": (1, {"node_sum": 2}),
    "electric/vector": (3, {"node_eq_C2": 2, "node_eq_C3": 1, "node_sum": 1}),
    "mechanical/holding": (3, {"grip_eq_B": 3, "grip_eq_load": 3, "grip_sum": 1}),
    "refrigeration/branch": (2, {"merge_eq_B": 2, "merge_sum": 1}),
    "refrigeration/branch_reduced": (1, {"merge_eq_B": 2}),
    "scale/m4": (4, {"node_eq_b2": 2, "node_eq_b3": 2, "node_eq_b4": 2, "node_sum": 1}),
    "scale/m4_scalar": (1, {"node_sum": 2}),
}


def _id(p: Path) -> str:
    return f"{p.parent.name}/{p.stem}"


def test_every_file_is_listed():
    assert sorted(map(_id, FILES)) == sorted(STRUCTURE)


@pytest.mark.parametrize("path", FILES, ids=[_id(p) for p in FILES])
def test_conforms_loads_and_compiles(path: Path):
    schema = json.loads((EXAMPLES.parent / "schemas" / "system.schema.json").read_text())
    assert conform(tomllib.loads(path.read_text()), schema, schema) == []
    plan = memory_coordinator(load_system(path)).handshake()
    n_boundary, index = STRUCTURE[_id(path)]
    assert len(plan.boundary) == n_boundary
    assert dict(zip(plan.constraints, plan.index.tolist())) == index

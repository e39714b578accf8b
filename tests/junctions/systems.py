"""Small systems around one node, built as dicts (what a TOML file parses into), for the junction tests.

Sources name the suppliers' files by absolute path, so the systems need no file of their own.
"""

from __future__ import annotations

import copy
from typing import Any

from cosim_bus.config import SystemFile, parse_system

from ..conftest import SERVICES

ELECTRIC = (SERVICES / "electric.py").as_posix()
LTI = f"{(SERVICES / 'lti.py').as_posix()}:LTI"


def sub(name: str, cls: str, **parameters: Any) -> dict[str, Any]:
    return {"name": name, "source": f"{ELECTRIC}:{cls}", "parameters": parameters}


def bond(subsystem: str, effort: str | None = "v", flow: str | None = "i", **more: Any) -> dict[str, Any]:
    b = {"subsystem": subsystem, **more}
    if effort is not None:
        b["effort"] = effort
    if flow is not None:
        b["flow"] = flow
    return b


def node(name: str, *bonds: dict[str, Any], kind: str = "common-effort", **more: Any) -> dict[str, Any]:
    return {"name": name, "kind": kind, "bond": list(bonds), **more}


def system(subsystems: list[dict[str, Any]], junctions: list[dict[str, Any]], **tables: Any) -> dict[str, Any]:
    return copy.deepcopy({"run": {"dt": 0.01, "t_end": 0.1},
                          "coordinator": {"lambda": 0.2, "n": 5, "eps0": 1.0},
                          "subsystem": subsystems, "junction": junctions, **tables})


def as_file(raw: dict[str, Any], *overrides: str) -> SystemFile:
    return SystemFile(parse_system(copy.deepcopy(raw), list(overrides)))


# -- the four causal cases of one common-effort node ----------------------------------------------------
def scalar_node() -> dict[str, Any]:
    """Three inductive branches and a current source: nobody decides v (scalar conflict, index 2)."""
    return system(
        [sub("src", "CurrentSource"), sub("L1", "InductiveBranch", i0=0.5),
         sub("L2", "InductiveBranch", L=1.0, i0=0.3), sub("L3", "InductiveBranch", diode=True, i0=0.2)],
        [node("n", bond("src", None, "i", sign=-1), bond("L1"), bond("L2"), bond("L3"), initial=0.4)])


def vector_node() -> dict[str, Any]:
    """Three capacitive branches (one with series resistance), an inductive branch and a source."""
    return system(
        [sub("src", "CurrentSource"), sub("C1", "CapacitiveBranch", G_leak=0.5),
         sub("C2", "CapacitiveBranch", C=0.5, diode=True), sub("C3", "CapacitiveBranch", C=2.0, R_s=0.5),
         sub("L", "InductiveBranch", E=0.5)],
        [node("n", bond("src", None, "i", sign=-1), bond("C1", initial=2 / 3), bond("C2", initial=1 / 3),
              bond("C3"), bond("L"))])


def no_conflict_node() -> dict[str, Any]:
    """One capacitor decides v for two inductive branches and a source; a second, conflicting node (two
    inductive branches and a source) gives the coordinator something to solve."""
    return system(
        [sub("src", "CurrentSource"), sub("C", "CapacitiveBranch"), sub("L1", "InductiveBranch"),
         sub("L2", "InductiveBranch", L=1.0), sub("src2", "CurrentSource", I1=0.0),
         sub("L3", "InductiveBranch", i0=0.5), sub("L4", "InductiveBranch", i0=0.5)],
        [node("a", bond("src", None, "i", sign=-1), bond("C"), bond("L1"), bond("L2")),
         node("b", bond("src2", None, "i", sign=-1), bond("L3"), bond("L4"))])


def stiff_node() -> dict[str, Any]:
    """An ideal voltage source in parallel with two capacitors and an inductive branch."""
    return system(
        [sub("E", "VoltageSource", V0=1.0, V1=0.2), sub("C1", "CapacitiveBranch", v0=1.0),
         sub("C2", "CapacitiveBranch", C=0.5, v0=1.0), sub("L", "InductiveBranch")],
        [node("n", bond("E", "v", None), bond("C1"), bond("C2"), bond("L"))])

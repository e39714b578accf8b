"""summary.json names the unit of each results column whose port declares one, a junction's boundary variables
and the constraints whose terms share one included (for plots and reports)."""

from __future__ import annotations

import json

from cosim_bus.config import load_system
from cosim_bus.runtime.local import run_memory

from ..conftest import ROOT


def test_units_come_from_the_ports_and_the_boundary_variables(tmp_path):
    system = load_system(ROOT / "examples" / "refrigeration" / "branch.toml", ["run.t_end=0.3"])
    summary = run_memory(system, tmp_path)
    # the junction's boundary variables are the evaporators' outlet flows: the unit of its flow ports; a
    # constraint (and its sliding variable) has the unit its terms share
    assert summary.units == {"A.p": "bar", "B.p": "bar", "line.mdot": "g/s", "z.merge_A": "g/s", "z.merge_B": "g/s",
                             "g.merge_eq_B": "bar", "s.merge_eq_B": "bar", "g.merge_sum": "g/s", "s.merge_sum": "g/s"}
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["units"] == summary.units
    # a boundary variable written by hand carries the unit the file gives it
    paper = run_memory(load_system(ROOT / "examples" / "paper" / "fig6a.toml", ["run.t_end=0.2", "boundary.z.unit=N"]),
                       tmp_path / "paper")
    assert paper.units == {"z.z": "N"}

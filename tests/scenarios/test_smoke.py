"""The paper's Fig. 6 (a) in memory: the minimal end-to-end scenario."""

from __future__ import annotations

import json

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import paper_system


def test_fig6a_in_memory(tmp_path):
    summary = run_memory(paper_system("fig6a"), tmp_path)
    assert summary.status == "completed" and summary.converged
    header, rows = read_results(tmp_path / "results.csv")
    assert header == ["t", "z.z", "s.g", "g.g", "A.y", "B.y", "remnant"]
    assert len(rows) == 101
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["status"] == "completed"
    assert on_disk["late_max_abs_g"] < 1e-4

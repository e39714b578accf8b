"""The paper's Fig. 6 (a) in memory: the minimal end-to-end scenario."""

from __future__ import annotations

import json

import pytest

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


def test_results_csv_on_disk_holds_every_completed_step_during_the_run(tmp_path):
    """Read from disk while the run goes on (after each step), results.csv holds the header, step 0 and every
    step completed so far, each row whole: the first lines of the finished file."""
    seen: dict[int, str] = {}

    def progress(done: int, planned: int) -> None:
        with open(tmp_path / "results.csv", encoding="utf-8") as f:  # a reader of its own, not the writer
            seen[done] = f.read()

    summary = run_memory(paper_system("fig6a", "run.t_end=3"), tmp_path, progress)
    assert summary.status == "completed" and summary.steps == 30
    lines = (tmp_path / "results.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    assert len(lines) == 32 and sorted(seen) == list(range(1, 31))
    for done, text in seen.items():
        assert text == "".join(lines[: done + 2]), (done, text[-300:])
        assert float(text.splitlines()[-1].split(",")[0]) == pytest.approx(0.1 * done, abs=1e-12)

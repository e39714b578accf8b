"""Two runs with the same subsystem names on one router answer only for themselves.

    cosim router ──┬── A, B  (run r1: fig6a, fct = tan)   ── cosim coordinate fig6a --run r1
                   └── A, B  (run r2: fig9b, fct = atan)  ── cosim coordinate fig9b --run r2

Both coordinators run at the same time; each run's results equal its memory run exactly.
"""

from __future__ import annotations

import json

import numpy as np

from cosim_bus.runtime.results import read_results

from .conftest import Processes, cosim

A = "services/paper_a.py:SubsystemA"
B = "services/paper_b.py:SubsystemB"
CASES = {"r1": "fig6a", "r2": "fig9b"}


def test_two_runs_with_the_same_names_on_one_router(procs: Processes, router, tmp_path):
    for run in CASES:
        for name, target in (("A", A), ("B", B)):
            procs.start(["serve", target, "--name", name, "--run", run, "--mode", "client", "--connect", router],
                        f"{name}-{run}")
    coordinators = {
        run: procs.start(["coordinate", f"examples/paper/{case}.toml", "--run", run, "--mode", "client", "--connect",
                          router, "--out", str(tmp_path / run), "--no-plots", "--stop-services",
                          "--set", "coordinator.zquery=exact", "--set", "run.t_end=5"], f"co-{run}")
        for run, case in CASES.items()}
    for run, co in coordinators.items():
        assert co.wait(120) == 0, procs.log(f"co-{run}")
    for run, case in CASES.items():
        mem = cosim("run", f"examples/paper/{case}.toml", "--transport", "memory", "--out", str(tmp_path / f"m-{run}"),
                    "--no-plots", "--set", "coordinator.zquery=exact", "--set", "run.t_end=5")
        assert mem.returncode == 0, mem.stdout + mem.stderr
        summary = json.loads((tmp_path / run / "summary.json").read_text())
        assert summary["status"] == "completed" and summary["run_id"] == run
        bus = np.array(read_results(tmp_path / run / "results.csv")[1])
        ref = np.array(read_results(tmp_path / f"m-{run}" / "results.csv")[1])
        np.testing.assert_allclose(bus, ref, rtol=0, atol=1e-12, equal_nan=True)
    # the two cases differ, so a run answered by the other run's services would not match its memory run
    a = np.array(read_results(tmp_path / "r1" / "results.csv")[1])
    b = np.array(read_results(tmp_path / "r2" / "results.csv")[1])
    assert a.shape == b.shape and not np.allclose(a[1:, 1], b[1:, 1])

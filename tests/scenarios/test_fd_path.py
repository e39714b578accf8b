"""The run path's central differences for ds/dz, against the subsystem's own d y^(q)/du on a nonlinear top.

fig6a's A has y'' = ... + tan(u): with jacobian = "fd" the coordinator differences top() with steps
h = fd_step * max(1, |z|) = 1e-6; central differences are accurate to O(h^2) (z agrees with the analytic
run to about 1e-10), forward ones to O(h) (about 1e-6).
"""

from __future__ import annotations

import numpy as np

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import paper_system


def z_column(out):
    header, rows = read_results(out / "results.csv")
    return np.array(rows)[:, header.index("z.z")]


def test_the_run_path_takes_central_differences(tmp_path):
    for form in ("exact", "window"):
        sets = ("coordinator.zquery=" + form, "run.t_end=3")
        run_memory(paper_system("fig6a", *sets, "coordinator.jacobian=auto"), tmp_path / f"auto-{form}")
        run_memory(paper_system("fig6a", *sets, "coordinator.jacobian=fd"), tmp_path / f"fd-{form}")
        gap = float(np.max(np.abs(z_column(tmp_path / f"fd-{form}") - z_column(tmp_path / f"auto-{form}"))))
        assert gap < 1e-8, (form, gap)
        # the exact form differences top() itself; the window form differentiates its series
        assert gap > 0.0 or form == "window"

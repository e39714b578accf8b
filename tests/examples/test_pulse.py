"""The hammer blow (examples/pulse): a 0.01 s pulse of force on a motion of period 8.9 s. Under error control the
macro step shrinks around the blow by far more than 100x and grows back, and the run stays within its tolerance
of the monolithic model the two linked masses make (one mass of 2 on the spring, struck by the blow)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim_bus.config import load_system
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

CASE = Path(__file__).resolve().parents[2] / "examples" / "pulse" / "hammer.toml"


def hammer():
    spec = importlib.util.spec_from_file_location("hammer", CASE.parent / "hammer.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.HammeredMass(m=1.0, k=1.0, impulse=0.5, at=3.0, width=0.01)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pulse")
    summary = run_memory(load_system(CASE, ["run.rtol=1e-3", "run.atol=1e-3"]), out)
    header, rows = read_results(out / "results.csv")
    return summary, {h: np.array(rows)[:, i] for i, h in enumerate(header)}


def test_the_step_shrinks_around_the_blow_and_grows_back(run):
    summary, cols = run
    assert summary.status == "completed" and summary.t_reached == 10.0
    t, dt = cols["t"][1:], cols["dt"][1:]
    near, far = np.abs(t - 3.0) < 0.05, np.abs(t - 3.0) > 0.5
    assert dt[near].min() * 100 < np.median(dt[far])  # the time scale changes by more than 100x ...
    assert dt[t > 4.0].min() > 10 * dt[near].min()  # ... and the step grows back after the blow
    assert summary.steps_rejected <= 0.05 * summary.steps


def test_the_run_stays_within_its_tolerance_of_the_monolithic_model(run):
    summary, cols = run
    a = hammer()
    sol = solve_ivp(lambda t, y: [y[1], (-y[0] + a.pulse(t)) / 2.0], (0.0, 10.0), [1.0, 0.0], method="DOP853",
                    rtol=1e-11, atol=1e-13, max_step=5e-4, dense_output=True)
    x = sol.sol(cols["t"])[0]
    error = max(np.max(np.abs(cols["A.x"] - x)), np.max(np.abs(cols["B.x"] - x)))
    assert 1e-5 < error < 3e-3, error  # tol 1e-3
    assert summary.error_estimate_final >= 0.5 * error

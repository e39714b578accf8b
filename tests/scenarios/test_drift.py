"""A run whose s converged while |g| stayed above tol is told what it is: the within-step drift of g on a
row of index 2 or more driven by a source that varies in time, not the convergence condition (Eq. 50).

The case is examples/electric/scalar.toml at dt = 0.1 s: three inductive branches and the current source
i_s = 1 + 0.5 sin(2 t) on one node, whose current sum (index 2) keeps late max|g| = 0.035 A with
late max|s| ~ 1e-16, of order lambda * dt * |i_s''| = 0.2 * 0.1 * 2.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cosim_bus.config import load_system
from cosim_bus.numerics.control import drifting
from cosim_bus.runtime.diagnostics import DriftRow, drift_advice
from cosim_bus.runtime.local import run_memory

from ..conftest import ROOT

SCALAR = ROOT / "examples" / "electric" / "scalar.toml"
VECTOR = ROOT / "examples" / "electric" / "vector.toml"


def _run(path, tmp_path, *overrides):
    return run_memory(load_system(path, ["run.dt=0.1", *overrides]), tmp_path)


def test_drift_on_an_index_2_row_is_named_with_what_reduces_it(tmp_path):
    held = _run(SCALAR, tmp_path / "hold")
    assert held.status == "completed" and not held.converged
    assert held.late_max_abs_s < 1e-12 and 0.02 < held.late_max_abs_g < 0.05  # s converged, g did not
    d = held.diagnosis
    assert "no single cause" not in d and "step size and stability" not in d  # the old words
    assert d.startswith(f"s has converged (late max|s| = {held.late_max_abs_s:.3g}: s = 0 at every step's end) "
                        f"but g has not: late max|g| = {held.late_max_abs_g:.3g} > tol = 0.01 on node_sum "
                        "(index 2). That is neither the convergence condition (paper Eq. 50) failing nor the "
                        "subsystems' stability: it is the within-step drift of g on a row of index 2 driven by the "
                        "time-varying source src.")
    assert "leaves |g| of order lambda * dt * |g''| (lambda * dt = 0.02 here)" in d
    assert 'a smaller dt (|g| in proportion); coordinator.coupling = "iterate" or "extrapolate"' in d
    assert "momentum" not in d  # a Kirchhoff row: no integral compares anything there
    # what it advises does reduce |g|: iterating the step's coupling, and a smaller dt
    iterated = _run(SCALAR, tmp_path / "iterate", "coordinator.coupling=iterate")
    assert iterated.converged and iterated.late_max_abs_g < held.late_max_abs_g / 10
    halved = _run(SCALAR, tmp_path / "half", "run.dt=0.05")
    assert halved.late_max_abs_g == pytest.approx(held.late_max_abs_g / 2, rel=0.1)
    # already iterating, with a tighter tol: the next step is the coupling's order
    tight = _run(SCALAR, tmp_path / "tight", "coordinator.coupling=iterate", "run.tol=1e-3")
    assert not tight.converged and "coordinator.coupling_order = 2 (now 1;" in tight.diagnosis
    assert "coordinator.coupling = " not in tight.diagnosis
    order2 = _run(SCALAR, tmp_path / "order2", "coordinator.coupling=iterate", "coordinator.coupling_order=2",
                  "run.tol=1e-3")
    assert order2.converged and order2.late_max_abs_g < tight.late_max_abs_g / 5


def test_the_console_says_s_converged_and_g_drifts(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(SCALAR), "--transport", "memory",
                           "--set", "run.dt=0.1", "--out", str(tmp_path), "--no-plots", "-q"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    verdict = next(line for line in lines if "late max|g|" in line and "final node" in line)
    assert verdict.startswith("  s converged, g drifts above tol (tol 0.01): late max|g| = 0.0349")
    assert "did not converge" not in proc.stdout and "Eq. 50) with lambda" not in proc.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["converged"] is False and f"  {summary['diagnosis']}" in lines


def test_a_junction_equality_row_is_offered_its_integrals(tmp_path):
    summary = _run(VECTOR, tmp_path, "run.tol=1e-3")
    assert summary.late_max_abs_s < 1e-12 and not summary.converged
    assert "on node_eq_C2 (index 2)" in summary.diagnosis
    assert ("for node_eq_C2, a momentum output (the integral of the effort) named on the bonds of junction node "
            "that decide it (C1, C2, C3), so that its equality rows compare integrals (drift-free rows)"
            in summary.diagnosis)


def test_drifting_needs_s_at_round_off_and_g_above_tol():
    assert drifting(1e-16, 0.035, 0.01)
    assert not drifting(1e-16, 0.005, 0.01)  # converged
    assert not drifting(1e-6, 0.035, 0.01)  # s has not converged: Eq. 50's diagnosis applies
    assert not drifting(float("nan"), 0.035, 0.01)


def test_drift_advice_follows_the_index_and_the_coupling():
    row = DriftRow("grip_eq_B", 3, 0.05, integral=("grip", "displacement", ("A", "B")))
    text = drift_advice([row], 1e-15, 0.01, 0.02, 0.01, "extrapolate", 1)
    assert "s = (lambda d/dt + 1)^2 g = 0 holds at the step ends" in text
    assert "of order lambda^2 * dt * |g^(3)| (lambda^2 * dt = 4e-06 here)" in text
    assert 'coordinator.coupling = "iterate" or coupling_order = 2' in text
    assert "a displacement output (the integral of the flow) named on the bonds of junction grip that decide " \
           "it (A, B)" in text
    assert "driven by what varies within the step" in text  # no source in the system
    assert text.endswith("or a smaller lambda (|g| in proportion, but ds/dz shrinks as lambda^2).")

"""A diverging run stops early and says which of n * eps0, eps0 or lambda to change (paper Eq. 50)."""

from __future__ import annotations

from cosim_bus.numerics.control import Causes, StepRecord, causes, growing
from cosim_bus.runtime.diagnostics import convergence_advice
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import paper_system


def rec(s: float, saturated: float = 0.0, remnant: float = 0.0, jacobian: float = 1.0) -> StepRecord:
    return StepRecord(s=s, saturated=saturated, remnant=remnant, jacobian=jacobian)


def test_growing_needs_a_steady_rise_by_the_factor():
    rising = [rec(1e-3 * 2.0**k) for k in range(12)]  # x 2048 over 11 steps
    assert growing(rising, window=10, growth=100.0, floor=1e-2)
    assert not growing(rising[:10], window=10, growth=100.0, floor=1e-2)  # not enough steps yet
    assert not growing(rising, window=10, growth=1e4, floor=1e-2)  # not enough growth
    dip = rising[:6] + [rec(1e-6)] + rising[7:]
    assert not growing(dip, window=10, growth=100.0, floor=1e-2)  # one step down breaks the rise
    assert not growing([rec(1e-12 * 2.0**k) for k in range(12)], window=10, growth=100.0, floor=1e-2)


def diagnose(history: list[StepRecord], n: int, eps0: float, lam: float) -> str:
    return convergence_advice(causes(history), n, eps0, lam)


def test_the_causes_are_numbers_of_the_last_steps():
    history = [rec(1.0, saturated=1.0, remnant=5.0, jacobian=1e-6)] + [rec(1.0, saturated=0.5, remnant=0.25,
                                                                            jacobian=0.5)] * 20
    assert causes(history) == Causes(saturated=0.5, remnant=0.25, jacobian=0.5)  # the first is 21 steps back
    assert causes([]) is None


def test_diagnose_names_the_parameter():
    assert "raise n" in diagnose([rec(1.0, saturated=1.0)] * 5, n=2, eps0=0.1, lam=0.5)
    assert "lower eps0" in diagnose([rec(1.0, remnant=3.0)] * 5, n=2, eps0=1.0, lam=0.5)
    assert "raise lambda" in diagnose([rec(1.0, jacobian=1e-5)] * 5, n=2, eps0=1.0, lam=0.01)
    assert "no single cause" in diagnose([rec(1.0)] * 5, n=2, eps0=1.0, lam=0.5)
    assert diagnose([], n=2, eps0=1.0, lam=0.5).startswith(
        "By the convergence condition (paper Eq. 50) with lambda = 0.5, n = 2, eps0 = 1: raise n * eps0 if")


def test_small_lambda_diverges_early_with_a_diagnosis(tmp_path):
    summary = run_memory(paper_system("fig6a", "coordinator.lambda=0.02", "run.t_end=30"), tmp_path)
    assert summary.status == "diverged"
    assert summary.failed_step is not None and summary.failed_step < 150  # stopped long before t_end
    assert "|s| grew at each of the last 10 steps" in summary.message
    assert "raise lambda" in summary.message and "Eq. 50" in summary.message
    rows = read_results(tmp_path / "results.csv")[1]
    assert len(rows) == summary.failed_step + 1


def test_too_small_n_eps0_is_named(tmp_path):
    summary = run_memory(paper_system("fig6b", "coordinator.eps0=0.05", "run.t_end=30"), tmp_path)
    assert summary.status == "diverged"
    assert "cut to eps0: z cannot follow the drift of s with n * eps0 = 0.05 per step, so raise n" in summary.message


def test_bounded_non_convergence_completes_with_a_diagnosis(tmp_path):
    summary = run_memory(paper_system("fig6b"), tmp_path)
    assert summary.status == "completed" and not summary.converged
    assert "lower eps0" in summary.diagnosis and "raise n" in summary.diagnosis
    converged = run_memory(paper_system("fig6a"), tmp_path / "ok")
    assert converged.converged and converged.diagnosis == ""

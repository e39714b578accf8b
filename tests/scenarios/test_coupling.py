"""The coupling forms on the paper's example in memory: hold is today's scheme, extrapolate and iterate
raise the order of the coupled scheme, and what a subsystem cannot serve is refused before step 0.

    coordinator ── memory ──┬── A (services/paper_a.py, or a variant of tests/scenarios/coupled.py)
                            └── B (services/paper_b.py)
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_bus.errors import ConfigError
from cosim_bus.runtime.local import memory_coordinator, run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import PAPER, ROOT, load_script, paper_system

acc = load_script(PAPER / "accuracy.py", "paper_accuracy_coupling")
VARIANTS = (Path(__file__).resolve().parent / "coupled.py").as_posix()
ELECTRIC = ROOT / "examples" / "electric"


def columns(out: Path) -> dict[str, np.ndarray]:
    header, rows = read_results(out / "results.csv")
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return {h: data[:, i] for i, h in enumerate(header)}


@pytest.fixture(scope="module")
def reference():
    return acc.reference("atan")


def error(reference, tmp_path, dt, integrator, *coupling):
    """max |A.y - reference| of the accuracy case (atan, consistent z0, exact z-queries) and its summary."""
    z0 = acc.algebraic_z(np.array([*acc.XA0, *acc.XB0]), "atan")
    out = tmp_path / f"{integrator}_{dt:g}_{'_'.join(coupling)}"
    system = paper_system("fig9b", *acc.overrides("atan", dt, integrator, z0), *coupling)
    summary = run_memory(system, out)
    c = columns(out)
    ref = acc.reference_on_grid(reference, c["t"], "atan")
    return float(np.max(np.abs(c["A.y"] - ref["A.y"]))), summary


def test_hold_is_the_default_and_the_summary_says_so(tmp_path):
    s = run_memory(paper_system("fig6a"), tmp_path)
    assert (s.coupling, s.coupling_order, s.coupling_passes_per_step) == ("hold", 0, 1.0)
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["coupling"] == "hold" and saved["coupling_passes_per_step"] == 1.0


def test_extrapolation_makes_heun_second_order_in_one_pass(reference, tmp_path):
    held = [error(reference, tmp_path, dt, "heun")[0] for dt in (0.1, 0.05)]
    lin = [error(reference, tmp_path, dt, "heun", "coordinator.coupling=extrapolate") for dt in (0.1, 0.05)]
    assert math.log2(held[0] / held[1]) < 1.4  # held: first order
    assert math.log2(lin[0][0] / lin[1][0]) > 1.8
    assert lin[1][0] < held[1] / 2
    for _, s in lin:
        assert s.status == "completed" and s.coupling == "extrapolate" and s.coupling_order == 1
        assert s.coupling_passes_per_step == 1.0


def test_iteration_makes_rk4_third_order_in_a_few_passes(reference, tmp_path):
    runs = [error(reference, tmp_path, dt, "rk4", "coordinator.coupling=iterate", "coordinator.coupling_order=2")
            for dt in (0.1, 0.05)]
    held = error(reference, tmp_path, 0.05, "rk4")[0]
    assert math.log2(runs[0][0] / runs[1][0]) > 2.7
    assert runs[1][0] < held / 100
    for _, s in runs:
        assert s.status == "completed" and s.coupling_unconverged_steps == 0
        assert 2.0 < s.coupling_passes_per_step < 4.5
        assert s.coupling_max_defect < 1e-6  # every kept pass settled: its z at t_(k+1) is the one found


def test_iteration_of_order_3_reaches_rk4s_fourth_order_from_the_first_step(reference, tmp_path):
    # the first step's start-up passes give it the cubic too: without them it is linear, and the scheme
    # third order (observed 2.84; with them 4.09, at 0.94 times the error of monolithic RK4)
    runs = [error(reference, tmp_path, dt, "rk4", "coordinator.coupling=iterate", "coordinator.coupling_order=3")
            for dt in (0.1, 0.05)]
    assert math.log2(runs[0][0] / runs[1][0]) > 3.7
    mono = acc.monolithic("atan", "rk4", 0.05)
    t = np.arange(len(mono["A.y"])) * 0.05
    assert runs[1][0] < 1.5 * float(np.max(np.abs(mono["A.y"] - acc.reference_on_grid(reference, t, "atan")["A.y"])))
    for _, s in runs:
        assert s.status == "completed" and s.coupling_unconverged_steps == 0
        assert 3 <= s.coupling_startup_passes <= 36  # sweeps of 3 passes over 1/3, 2/3 and the whole first step
        assert s.coupling_passes_per_step < 4.5


def test_start_up_attempts_stay_within_the_protocols_bound(tmp_path):
    # attempts are numbered 0..64 on the wire: with coupling_max_passes = 62 a start-up of order 3 has no room
    # (its sweeps take 3 attempts each, and the plain passes after it up to 62), so the first step is plain
    for passes, startup in ((20, True), (62, False)):
        s = run_memory(paper_system("coupling", f"coordinator.coupling_max_passes={passes}", "run.t_end=1"),
                       tmp_path / str(passes))
        assert s.status == "completed", s.message
        assert (s.coupling_startup_passes > 0) == startup


def test_a_start_up_in_the_reaching_phase_is_given_up_after_its_first_pass(tmp_path):
    # fig12a starts far from the sliding surface: the first pass ends saturated, and the step goes on as held
    s = run_memory(paper_system("fig12a", "coordinator.coupling=iterate", "coordinator.coupling_order=3"), tmp_path)
    assert s.status == "completed" and s.converged and s.coupling_startup_passes == 1


def test_a_source_that_cannot_repeat_steps_takes_part_in_iterate_without_a_start_up(tmp_path):
    # a source's steps do not depend on the guess, so it need not repeat them; only a start-up over parts
    # of the first step would step it again, and there is none then (the first step is linear, as later ones)
    src = f"subsystem.src.source={VARIANTS}:NoCheckpointSource"
    system = ELECTRIC / "scalar.toml"
    from cosim_bus.config import load_system

    for order in (1, 3):
        s = run_memory(load_system(system, [src, "coordinator.coupling=iterate", f"coordinator.coupling_order={order}",
                                            "run.t_end=1.0"]), tmp_path / str(order))
        assert s.status == "completed", s.message
        assert s.coupling_startup_passes == 0 and s.coupling_passes_per_step > 1.5
    full = run_memory(load_system(system, ["coordinator.coupling=iterate", "coordinator.coupling_order=3",
                                           "run.t_end=1.0"]), tmp_path / "repeats")
    assert full.status == "completed" and full.coupling_startup_passes > 0
    # the run says before step 0 that its order is capped, and why
    from cosim_bus.runtime.diagnostics import startup_note

    for sets, said in (([src], "source src cannot repeat steps"), ([], "")):
        co = memory_coordinator(load_system(system, [*sets, "coordinator.coupling=iterate",
                                                     "coordinator.coupling_order=3"]))
        co.handshake()
        note = startup_note(co.config.coordinator, co.plan, co.descriptions)
        assert (said in note and "third order at most" in note) if said else note == ""


def test_with_euler_the_polynomial_changes_nothing_but_the_passes(tmp_path):
    # explicit Euler reads its inputs at t_k only: extrapolating z over the step gives the held results
    held = run_memory(paper_system("fig9b"), tmp_path / "hold")
    extra = run_memory(paper_system("fig9b", "coordinator.coupling=extrapolate"), tmp_path / "extra")
    assert held.status == extra.status == "completed"
    np.testing.assert_array_equal(columns(tmp_path / "hold")["A.y"], columns(tmp_path / "extra")["A.y"])


def variant(cls: str, *more: str):
    return paper_system("fig9b", f"subsystem.A.source={VARIANTS}:{cls}", *more)


def test_a_subsystem_that_holds_its_inputs_is_refused_by_extrapolate():
    co = memory_coordinator(variant("HeldA", "coordinator.coupling=extrapolate"))
    with pytest.raises(ConfigError) as err:
        co.handshake()
    (problem,) = err.value.problems
    assert problem.startswith("subsystem.A: ") and "input_order" in problem and 'coupling = "hold"' in problem


def test_an_order_above_what_a_subsystem_uses_is_refused_naming_the_order_it_uses(tmp_path):
    co = memory_coordinator(paper_system("fig9b", "coordinator.coupling=extrapolate", "coordinator.coupling_order=4",
                                         f"subsystem.B.source={VARIANTS}:HeldA"))
    with pytest.raises(ConfigError, match=r"subsystem\.B: .*holds its inputs"):
        co.handshake()


def test_a_subsystem_without_checkpoints_is_refused_by_iterate():
    co = memory_coordinator(variant("NoCheckpointA", "coordinator.coupling=iterate"))
    with pytest.raises(ConfigError) as err:
        co.handshake()
    (problem,) = err.value.problems
    assert problem.startswith("subsystem.A: ") and "save_state" in problem and "extrapolate" in problem
    # the same subsystem is fine where no step is repeated
    memory_coordinator(variant("NoCheckpointA", "coordinator.coupling=extrapolate")).handshake()


def test_a_pass_that_fails_names_the_step_and_the_pass_and_keeps_the_completed_steps(tmp_path):
    s = run_memory(variant("RefusesRepeatsA", "coordinator.coupling=iterate", "subsystem.A.parameters.integrator=rk4",
                           "subsystem.B.parameters.integrator=rk4"), tmp_path)
    assert s.status == "failed" and s.failed_step == 3 and s.subsystem == "A"
    assert "failed at step 3, pass 2 (t = 0.3 s)" in s.message and "cannot repeat the step from t = 0.3" in s.message
    assert len(columns(tmp_path)["t"]) == 4  # t = 0 and the three completed steps


def test_an_unstable_extrapolation_says_why(tmp_path):
    # on fig6c (lambda = dt) |s| swings up within the paper's 10 s and passes the divergence test later: when
    # exactly depends on rounding, so the run is given the time to get there
    s = run_memory(paper_system("fig6c", "coordinator.coupling=extrapolate", "subsystem.A.parameters.integrator=heun",
                                "subsystem.B.parameters.integrator=heun", "run.t_end=200"), tmp_path)
    assert s.status == "diverged"
    assert "lambda >= 2 dt" in s.message and "lambda / dt = 1" in s.message and "coupling = \"iterate\"" in s.message


def test_the_console_warns_before_an_extrapolation_outside_the_stable_region(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", "examples/paper/fig6c.toml", "--transport",
                           "memory", "--out", str(tmp_path), "--no-plots", "--set", "coordinator.coupling=extrapolate",
                           "--set", "run.t_end=0.5"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "coupling extrapolate (order 1)" in proc.stdout
    assert "warning: coupling = \"extrapolate\"" in proc.stdout and "lambda >= 2 dt" in proc.stdout
    assert "1 pass per step (subsystem steps per macro step" in proc.stdout


def test_the_coupling_example_of_the_readme(tmp_path):
    s = run_memory(paper_system("coupling"), tmp_path / "iterate")
    held = run_memory(paper_system("coupling", "coordinator.coupling=hold"), tmp_path / "hold")
    assert s.coupling == "iterate" and s.coupling_order == 3 and s.converged
    assert 2.5 < s.coupling_passes_per_step < 4.0 and s.coupling_unconverged_steps == 0
    assert s.coupling_startup_passes >= 3
    assert s.late_max_abs_g < 2e-6 < 1e-3 < held.late_max_abs_g  # observed 1.2e-6 and 5.3e-3


def test_a_window_reaching_outside_the_models_domain_narrows_instead_of_failing(tmp_path):
    # n * eps0 = 20: the first windows reach u = 20, where sqrt(2 - u) is refused; the solution stays near 0
    sets = (f"subsystem.A.source={VARIANTS}:BoundedDomainA", "boundary.z.initial=0.0", "run.t_end=3")
    exact = run_memory(paper_system("fig9b", *sets, "coordinator.zquery=exact"), tmp_path / "exact")
    window = run_memory(paper_system("fig9b", *sets), tmp_path / "window")
    assert exact.status == window.status == "completed", window.message
    assert window.window_fallbacks > 0
    a, b = columns(tmp_path / "exact"), columns(tmp_path / "window")
    np.testing.assert_allclose(b["A.y"], a["A.y"], rtol=0, atol=1e-9)
    assert window.round_trips_per_step < exact.round_trips_per_step


CASES = ("fig6a", "fig6b", "fig6c", "fig9a", "fig9b", "fig12a", "fig12a_n10", "fig12b", "fig12b_n3")


def test_iterate_keeps_the_outcome_of_every_paper_case(tmp_path):
    passes = []
    for case in CASES:
        held = run_memory(paper_system(case), tmp_path / f"{case}_hold")
        it = run_memory(paper_system(case, "coordinator.coupling=iterate"), tmp_path / f"{case}_iterate")
        assert it.status == held.status == "completed", (case, it.message)
        assert it.converged == held.converged, case
        passes.append(it.coupling_passes_per_step)
    assert max(passes) < 6 and sum(passes) / len(passes) < 4


def test_the_readme_shows_what_the_coupling_example_prints(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", "examples/paper/coupling.toml", "--transport",
                           "memory", "--out", str(tmp_path), "--no-plots"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    readme = (ROOT / "README.md").read_text()
    for line in proc.stdout.splitlines():
        if line.startswith(("  coupling iterate", "  converged")):
            assert line in readme, line


def test_coupling_tol_sets_how_far_iterate_takes_each_step(tmp_path):
    """A looser coupling_tol stops iterating sooner (fewer passes per step) and leaves each kept pass's defect
    within it; a tighter one takes more passes and comes closer to the iteration's fixed point (the run with
    coupling_tol = 1e-12)."""
    runs = {}
    for tol in (1e-2, 1e-4, 1e-6, 1e-12):
        out = tmp_path / f"tol_{tol:g}"
        s = run_memory(paper_system("coupling", f"coordinator.coupling_tol={tol!r}", "run.t_end=3"), out)
        assert s.status == "completed" and s.coupling_unconverged_steps == 0, (tol, s.message)
        assert s.config["coordinator"]["coupling_tol"] == tol
        assert s.coupling_max_defect <= tol, tol  # |z| < 1 here: the tolerance is absolute
        runs[tol] = s, columns(out)
    ref = runs[1e-12][1]
    passes = [s.coupling_passes_per_step for s, _ in runs.values()]
    gaps = [float(np.max(np.abs(c["z.z"] - ref["z.z"]))) for _, c in list(runs.values())[:-1]]
    assert passes == sorted(passes) and len(set(passes)) == len(passes), passes  # observed 1.17, 2.13, 3.5, 4.43
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 1e-8 < 1e-4 < gaps[0], gaps  # 8e-4, 1.4e-5, 6.7e-10

"""Error control: with ``[run] rtol`` / ``atol`` the macro step varies, each step checked by step doubling
(the step against its two half steps, from the subsystems' checkpoints) and redone shorter where the estimate
exceeds the tolerance per unit step. Checked against a reference 10 times finer than any step it takes, with
a coupling of the integrators' order (RK4, extrapolated), from the paper example's consistent start."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from cosim_bus.config import load_system
from cosim_bus.errors import ConfigError
from cosim_bus.runtime.local import memory_coordinator, run_memory

ROOT = Path(__file__).resolve().parents[2]
COUPLING = ROOT / "examples" / "paper" / "coupling.toml"
FIG6A = ROOT / "examples" / "paper" / "fig6a.toml"
EXTRAPOLATE = ("coordinator.coupling=extrapolate", "coordinator.coupling_order=1")


def table(out: Path) -> tuple[list[str], np.ndarray]:
    with (out / "results.csv").open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[list[str], np.ndarray]:
    out = tmp_path_factory.mktemp("reference")
    run_memory(load_system(COUPLING, ["run.dt=0.01"]), out)  # iterate, order 3: far below 1e-5 here
    return table(out)


def achieved(reference, out: Path) -> float:
    header, ref = reference
    _, got = table(out)
    cols = [header.index(c) for c in ("z.z", "A.y", "B.y")]
    return max(float(np.max(np.abs(CubicSpline(ref[:, 0], ref[:, c])(got[:, 0]) - got[:, c]))) for c in cols)


@pytest.mark.parametrize("tol", [1e-3, 1e-4])
def test_the_error_is_held_to_the_tolerance_and_estimated(tmp_path, reference, tol):
    summary = run_memory(load_system(COUPLING, [*EXTRAPOLATE, f"run.rtol={tol}", f"run.atol={tol}"]), tmp_path)
    assert summary.status == "completed" and summary.t_reached == 10.0
    error = achieved(reference, tmp_path)
    assert 0.1 * tol <= error <= 3 * tol, error
    # the estimate: conservative, never optimistic by more than 2x, within 20x of the error
    assert 0.5 * error <= summary.error_estimate_final <= 20 * error
    assert summary.steps_accepted == summary.steps and summary.steps_rejected >= 1  # the held first step
    _, got = table(tmp_path)
    steps = np.diff(got[:, 0])
    assert np.all(steps > 0) and got[-1, 0] == 10.0
    assert summary.dt_smallest == pytest.approx(steps.min()) and summary.dt_largest == pytest.approx(steps.max())
    assert summary.dt_largest <= 0.25  # lambda / 2 for extrapolate


@pytest.mark.parametrize("order", [2, 3])
def test_iterate_holds_the_error_to_the_tolerance_in_few_steps(tmp_path, reference, order):
    summary = run_memory(load_system(COUPLING, [f"coordinator.coupling_order={order}", "run.rtol=1e-4",
                                                "run.atol=1e-4"]), tmp_path)
    assert summary.status == "completed" and summary.coupling == "iterate"
    error = achieved(reference, tmp_path)
    assert 0.1 * 1e-4 <= error <= 3 * 1e-4, error
    assert 0.5 * error <= summary.error_estimate_final <= 20 * error
    assert summary.coupling_startup_passes == 0  # error control starts short instead
    assert summary.dt_largest <= 0.5 / 2  # the step is bounded by lambda, a kept step is half of it


def test_a_tighter_tolerance_takes_more_and_shorter_steps_for_a_smaller_error(tmp_path, reference):
    loose = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "run.rtol=1e-3", "run.atol=1e-3"]), tmp_path / "a")
    tight = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "run.rtol=1e-4", "run.atol=1e-4"]), tmp_path / "b")
    assert tight.steps > 2 * loose.steps and tight.dt_median < loose.dt_median
    assert achieved(reference, tmp_path / "b") < achieved(reference, tmp_path / "a") / 5


def test_an_inconsistent_start_is_reached_then_controlled(tmp_path):
    # fig6a: s = 0.889 at t = 0, one Newton step per macro step (n = 1): z is not held to the tolerance while
    # it reaches the sliding surface (its path depends on the number of steps, not their length)
    summary = run_memory(load_system(FIG6A, ["run.rtol=1e-3", "run.atol=1e-3"]), tmp_path)
    assert summary.status == "completed" and summary.converged
    assert summary.late_max_abs_s < 1e-5


def test_a_tolerance_that_cannot_be_met_at_dt_min_fails_naming_what_and_keeps_the_rows(tmp_path):
    summary = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "run.rtol=1e-14", "run.atol=1e-14",
                                                "run.dt_min=0.01", "run.t_end=2.0"]), tmp_path)
    assert summary.status == "failed"
    assert "(run.dt_min) is" in summary.message and "the tolerance cannot be met" in summary.message
    assert "loosen rtol / atol or lower run.dt_min" in summary.message
    _, got = table(tmp_path)
    assert len(got) == summary.steps + 1  # every row kept that was completed


@pytest.mark.parametrize("overrides, problem", [
    (["run.rtol=-1e-3"], "run.rtol: input should be greater than 0"),
    (["run.atol=nan"], "run.atol: input should be a finite number"),
    (["run.dt_min=1e-3"], "run.dt_min: bounds a step that varies; give run.rtol and/or run.atol too"),
    (["run.rtol=1e-3", "run.dt_min=0.05", "run.dt_max=0.01"], "run.dt_min: 0.05 is larger than run.dt_max = 0.01"),
    (["run.rtol=1e-3", "run.dt_min=0.5"], "run.dt_min: 0.5 is larger than the first step run.dt = 0.1"),
    (["run.rtol=1e-3", "run.estimator=defect"], "run.estimator: input should be 'doubling'"),
])
def test_bad_settings_are_configuration_errors_naming_the_key(overrides, problem):
    with pytest.raises(ConfigError) as info:
        load_system(COUPLING, overrides)
    assert any(p.startswith(problem) for p in info.value.problems), info.value.problems


def test_a_subsystem_without_checkpoints_is_refused_before_step_0(tmp_path):
    (tmp_path / "b.py").write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT / 'services')!r})\n"
        "from paper_b import SubsystemB\n"
        "from cosim_bus import Subsystem\n\n\n"
        "class Forgetful(SubsystemB):\n"
        "    save_state = Subsystem.save_state\n"
        "    restore_state = Subsystem.restore_state\n")
    text = FIG6A.read_text().replace("../../services/paper_b.py:SubsystemB", "b.py:Forgetful")
    (tmp_path / "sys.toml").write_text(text.replace("../../services/", f"{ROOT / 'services'}/"))
    with pytest.raises(ConfigError) as info:
        memory_coordinator(load_system(tmp_path / "sys.toml", ["run.rtol=1e-3"])).handshake()
    assert info.value.problems == [
        "subsystem.B: run.rtol / run.atol check each step by redoing it as two half steps from the subsystems' "
        "checkpoints, but B cannot save and restore its state (its class implements no save_state / "
        "restore_state); give a fixed step (no rtol / atol)"]


def test_the_summary_of_a_fixed_step_has_the_step_counts_and_no_estimate(tmp_path):
    summary = run_memory(load_system(COUPLING, ["run.t_end=1.0"]), tmp_path)
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["steps_accepted"] == 10 and saved["steps_rejected"] == 0
    assert saved["dt_smallest"] == saved["dt_largest"] == saved["dt_median"] == 0.1
    assert saved["error_estimate_final"] is None and math.isnan(summary.error_estimate_max)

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
    (["run.rtol=1e-3", "run.estimator=richardson"], "run.estimator: input should be 'doubling' or 'defect'"),
    (["run.estimator=doubling"], "run.estimator: \"doubling\" redoes every step as two half steps, which only "
                                 "error control does"),
    (["run.output_interval=0.25"], "run.output_interval: 0.25 s is not a whole number of steps of run.dt = 0.1 s"),
    (["run.rtol=1e-3", "run.output_interval=0"], "run.output_interval: input should be greater than 0"),
    (["run.rtol=1e-3", "run.output_interval=inf"], "run.output_interval: input should be a finite number"),
])
def test_bad_settings_are_configuration_errors_naming_the_key(overrides, problem):
    with pytest.raises(ConfigError) as info:
        load_system(COUPLING, overrides)
    assert any(p.startswith(problem) for p in info.value.problems), info.value.problems


def forgetful(tmp_path: Path) -> Path:
    """fig6a with a B that keeps no checkpoints."""
    (tmp_path / "b.py").write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT / 'services')!r})\n"
        "from paper_b import SubsystemB\n"
        "from cosim_bus import Subsystem\n\n\n"
        "class Forgetful(SubsystemB):\n"
        "    save_state = Subsystem.save_state\n"
        "    restore_state = Subsystem.restore_state\n")
    text = COUPLING.read_text().replace("../../services/paper_b.py:SubsystemB", "b.py:Forgetful")
    (tmp_path / "sys.toml").write_text(text.replace("../../services/", f"{ROOT / 'services'}/"))
    return tmp_path / "sys.toml"


def test_doubling_refuses_a_subsystem_without_checkpoints_before_step_0(tmp_path):
    system = load_system(forgetful(tmp_path), [*EXTRAPOLATE, "run.rtol=1e-3", "run.estimator=doubling"])
    with pytest.raises(ConfigError) as info:
        memory_coordinator(system).handshake()
    assert info.value.problems == [
        "subsystem.B: run.estimator = \"doubling\" checks each step by redoing it as two half steps from the "
        "subsystems' checkpoints, but B cannot save and restore its state (its class implements no save_state / "
        "restore_state); use estimator = \"defect\" (no step redone: the estimate predicts the next step only) or "
        "a fixed step"]


def test_without_checkpoints_the_step_still_varies_by_prediction_only(tmp_path, reference):
    summary = run_memory(load_system(forgetful(tmp_path), [*EXTRAPOLATE, "run.rtol=1e-4", "run.atol=1e-4"]),
                         tmp_path / "out")
    assert summary.status == "completed" and summary.estimator == "defect"
    assert summary.steps_rejected == 0 and summary.rejections == []  # nothing can be taken back
    assert summary.dt_smallest < summary.dt_largest
    assert summary.dt_smallest <= 1e-3 * 0.1 * 1.000001  # it starts short: the first step cannot be redone
    assert achieved(reference, tmp_path / "out") <= 3e-4


@pytest.mark.parametrize("order", [2, 3])
def test_the_defect_of_iterate_holds_the_error_to_the_tolerance_at_no_extra_pass(tmp_path, reference, order):
    summary = run_memory(load_system(COUPLING, [f"coordinator.coupling_order={order}", "run.rtol=1e-4",
                                                "run.atol=1e-4", "run.estimator=defect"]), tmp_path)
    assert summary.status == "completed" and summary.estimator == "defect"
    error = achieved(reference, tmp_path)
    assert 0.1 * 1e-4 <= error <= 3 * 1e-4, error
    assert summary.error_estimate_of == "outputs" and 0.5 * error <= summary.error_estimate_final <= 20 * error
    doubled = run_memory(load_system(COUPLING, [f"coordinator.coupling_order={order}", "run.rtol=1e-4",
                                                "run.atol=1e-4"]), tmp_path / "doubled")
    passes = summary.coupling_passes_per_step * summary.steps
    assert passes < 0.9 * doubled.coupling_passes_per_step * doubled.steps  # no pass spent on the estimate


def test_the_defect_of_extrapolate_bounds_the_inputs_error(tmp_path, reference):
    summary = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "coordinator.coupling_order=1", "run.rtol=1e-4",
                                                "run.atol=1e-4", "run.estimator=defect"]), tmp_path)
    assert summary.status == "completed" and summary.error_estimate_of == "inputs"
    assert 0.1 * 1e-4 <= achieved(reference, tmp_path) <= 3e-4
    assert 0 < summary.error_estimate_max <= 1e-4 * (1 + 1.0)  # each kept step within atol + rtol |z|


def test_the_steps_land_on_every_output_time(tmp_path, reference):
    summary = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "run.rtol=1e-4", "run.atol=1e-4",
                                                "run.output_interval=0.25", "run.t_end=2.1"]), tmp_path)
    assert summary.status == "completed" and summary.t_reached == 2.1
    header, got = table(tmp_path)
    assert header[-1] == "dt" and math.isnan(got[0, -1])
    assert got[:, 0].tolist() == [i * 0.25 for i in range(9)] + [2.1]  # exactly, and the end
    assert summary.steps > len(got) - 1 and summary.output_interval == 0.25  # steps between the rows
    assert np.all(got[1:, -1] > 0) and np.all(got[1:, -1] <= 0.25 + 1e-12)
    assert achieved(reference, tmp_path) <= 3e-4


def test_a_fixed_step_writes_every_output_interval_the_same_rows(tmp_path):
    every = run_memory(load_system(COUPLING, ["run.t_end=2.0"]), tmp_path / "all")
    some = run_memory(load_system(COUPLING, ["run.t_end=2.0", "run.output_interval=0.5"]), tmp_path / "some")
    assert every.steps == some.steps == 20 and some.t_reached == 2.0
    rows = (tmp_path / "all" / "results.csv").read_text().splitlines()
    assert (tmp_path / "some" / "results.csv").read_text().splitlines() == [rows[0], *rows[1::5]]
    assert some.final_z == every.final_z and some.late_max_abs_g == every.late_max_abs_g


KICKED = """
import sys
import numpy as np
sys.path.insert(0, {services!r})
from paper_a import SubsystemA


class Kicked(SubsystemA):
    \"\"\"A with a force that jumps by 0.3 at t = 1 s: no step, however short, is smooth across it.\"\"\"

    def __init__(self, **kw):
        super().__init__(**kw)
        self._t = 0.0

    def force(self, t):
        return 0.3 if t >= 1.0 else 0.0

    def step(self, t, dt, u):
        fct = self._fct

        def rhs(tau, x):
            return np.array([x[1], -x[0] - x[1] - x[2] + fct(u.at(tau)["u"]) + self.force(tau), x[0] + x[1]])

        self._x = self._integrate(rhs, t, self._x, dt)
        self._t = t + dt

    def save_state(self):
        return np.append(self._x, self._t).tobytes()

    def restore_state(self, data):
        a = np.frombuffer(data, dtype=float).copy()
        self._x, self._t = a[:3], float(a[3])

    def top(self, u):
        return {{"y": super().top(u)["y"] + self.force(self._t)}}
"""


def test_a_tolerance_lost_later_in_the_run_fails_at_that_step_and_keeps_the_rows(tmp_path):
    (tmp_path / "a.py").write_text(KICKED.format(services=str(ROOT / "services")))
    text = COUPLING.read_text().replace("../../services/paper_a.py:SubsystemA", "a.py:Kicked")
    (tmp_path / "sys.toml").write_text(text.replace("../../services/", f"{ROOT / 'services'}/"))
    summary = run_memory(load_system(tmp_path / "sys.toml", [*EXTRAPOLATE, "run.rtol=1e-4", "run.atol=1e-4",
                                                             "run.dt=1e-3", "run.dt_min=1e-4", "run.t_end=2.0"]),
                         tmp_path / "out")
    assert summary.status == "failed" and "the tolerance cannot be met" in summary.message
    assert summary.failed_step == summary.steps > 10  # the step after the last one kept, not step 0
    assert 0.9 < summary.t_reached < 1.0 + 1e-9
    assert f"failed at step {summary.steps} (t = " in summary.message
    _, got = table(tmp_path / "out")
    assert len(got) == summary.steps + 1 and got[-1, 0] == summary.t_reached


def test_the_summary_of_a_fixed_step_has_the_step_counts_and_the_free_estimate(tmp_path, reference):
    summary = run_memory(load_system(COUPLING, ["run.t_end=10.0"]), tmp_path)
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["steps_accepted"] == 100 and saved["steps_rejected"] == 0
    assert saved["dt_smallest"] == saved["dt_largest"] == saved["dt_median"] == 0.1
    assert saved["estimator"] == "defect" and saved["error_estimate_of"] == "outputs"  # iterate: Milne
    error = achieved(reference, tmp_path)
    assert 0.5 * error <= summary.error_estimate_final <= 50 * error, (summary.error_estimate_final, error)
    held = run_memory(load_system(COUPLING, ["run.t_end=1.0", "coordinator.coupling=hold"]), tmp_path / "held")
    assert held.error_estimate_of == "inputs" and held.error_estimate_max > 0


def test_the_plots_of_a_varying_step_show_its_size_and_the_steps_redone(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from cosim_bus.plotting import STEP_PLOT, build_figures

    summary = run_memory(load_system(COUPLING, [*EXTRAPOLATE, "run.rtol=1e-3", "run.atol=1e-3", "run.t_end=2.0"]),
                         tmp_path)
    assert summary.steps_rejected >= 1 and len(summary.rejections) == summary.steps_rejected
    assert {"t", "dt", "estimate_over_tol", "dominated_by"} <= set(summary.rejections[0])
    figures = build_figures(tmp_path)
    ax = figures[STEP_PLOT].axes[0]
    kept, redone = ax.get_lines()[:2]
    _, got = table(tmp_path)
    assert kept.get_xdata().tolist() == got[1:, 0].tolist() and kept.get_ydata().tolist() == got[1:, -1].tolist()
    assert len(redone.get_xdata()) == summary.steps_rejected and ax.get_yscale() == "log"
    fixed = run_memory(load_system(COUPLING, ["run.t_end=1.0"]), tmp_path / "fixed")
    assert fixed.status == "completed" and STEP_PLOT not in build_figures(tmp_path / "fixed")

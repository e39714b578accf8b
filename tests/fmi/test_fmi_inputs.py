"""FMUs (cosim_bus.fmi) with inputs that are polynomials over the step: set with fmi2SetReal at every time
the FMU is evaluated at (the integrator's stages, the bisection of located events, the step's end).

The example FMU of examples/fmu/paper_a (the paper's subsystem A in C) must then equal the Python
services/paper_a.py:SubsystemA, which reads ``u.at(tau)`` at its stages, bit for bit; the end stop of
examples/fmu/end_stop, driven by a ramp, must meet the stop where the exact solution does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim_bus import Inputs
from cosim_bus.fmi import FMU
from cosim_bus.subsystem import MAX_INPUT_ORDER

from ..conftest import load_script

ROOT = Path(__file__).resolve().parents[2]
build = load_script(ROOT / "examples" / "fmu" / "build.py", "fmu_inputs_build")
SubsystemA = load_script(ROOT / "services" / "paper_a.py", "fmu_inputs_paper_a").SubsystemA
X0 = {"x1": 0.5, "x2": -0.25, "x3": 2.0}


@pytest.fixture(scope="module")
def paper_a(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMU")
    return build.build(ROOT / "examples" / "fmu" / "paper_a", tmp_path_factory.mktemp("fmu"))


@pytest.fixture(scope="module")
def end_stop(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMU")
    return build.build(ROOT / "examples" / "fmu" / "end_stop", tmp_path_factory.mktemp("fmu"))


def polynomial(k: int, dt: float) -> Inputs:
    """The input of step k: u, u', u'' at its start, changing from step to step."""
    t = k * dt
    return Inputs({"u": 0.3 * math.sin(k)}, t, [{"u": 0.5 * math.cos(k)}, {"u": -0.4}])


def snapshot(sub: FMU) -> tuple[object, ...]:
    return sub._t, sub._x[:], sub._z[:], sub._next_event, sub.events_handled, sub.derivatives(), \
        sub.top({"u": 0.2})


def test_an_fmu_with_inputs_declares_polynomial_inputs(paper_a):
    assert FMU(fmu=str(paper_a)).describe().input_order == MAX_INPUT_ORDER


@pytest.mark.parametrize("integrator, substeps", [("euler", 1), ("heun", 1), ("rk4", 1), ("rk4", 4)])
def test_held_inputs_step_as_a_plain_mapping_does(paper_a, integrator, substeps):
    """Held, the inputs are set once per step as before: ``Inputs`` without derivatives, a plain mapping and
    the Python A (held inputs) agree bit for bit."""
    sub, plain = (FMU(fmu=str(paper_a), integrator=integrator, substeps=substeps, start=X0) for _ in range(2))
    ref = SubsystemA(fct="tan", x0=tuple(X0.values()), integrator=integrator)
    h = 0.1 / substeps
    for k in range(20):
        values = {"u": 0.3 * math.sin(k)}
        sub.step(0.1 * k, 0.1, Inputs(values, 0.1 * k))
        plain.step(0.1 * k, 0.1, dict(values))
        for j in range(substeps):  # A has no substeps: the same integrator steps one by one
            ref.step(0.1 * k + j * h, h, Inputs(values, 0.1 * k))
        assert snapshot(sub) == snapshot(plain)
        assert sub.derivatives() == ref.derivatives()


@pytest.mark.parametrize("integrator, substeps", [("euler", 1), ("heun", 1), ("rk4", 1), ("heun", 3), ("rk4", 4)])
def test_a_polynomial_input_gives_the_python_subsystem_bit_for_bit(paper_a, integrator, substeps):
    sub = FMU(fmu=str(paper_a), integrator=integrator, substeps=substeps, start=X0)
    held = FMU(fmu=str(paper_a), integrator=integrator, substeps=substeps, start=X0)
    ref = SubsystemA(fct="tan", x0=tuple(X0.values()), integrator=integrator)
    dt = 0.1
    h = dt / substeps
    for k in range(20):
        u = polynomial(k, dt)
        sub.step(k * dt, dt, u)
        held.step(k * dt, dt, Inputs(dict(u), u.t))
        for j in range(substeps):  # A reads u.at(tau) at absolute times: the same polynomial for each substep
            ref.step(k * dt + j * h, h, u)
        assert sub.derivatives() == ref.derivatives(), k
        assert sub.top({"u": 0.2}) == ref.top({"u": 0.2})
    if integrator == "euler" and substeps == 1:  # Euler evaluates at the step's start only: held is the same
        assert held.derivatives() == sub.derivatives()
    else:
        assert held.derivatives() != sub.derivatives()


RAMP_A, RAMP_B, K, DT, STEPS = 0.5, 0.3, 10.0, 0.1, 30


def ramp_exact(t: float) -> float:
    """The end stop driven by u = a + b t: x = a t + b t^2 / 2 up to the stop x = 1 at t_c (1.41 s, inside a
    step), then e = x - 1 obeys e' = a + b t - k e, e(t_c) = 0."""
    t_c = (-RAMP_A + math.sqrt(RAMP_A**2 + 2 * RAMP_B)) / RAMP_B
    if t <= t_c:
        return RAMP_A * t + RAMP_B * t * t / 2

    def particular(s: float) -> float:
        return (RAMP_A + RAMP_B * s) / K - RAMP_B / K**2

    return 1.0 + particular(t) - particular(t_c) * math.exp(-K * (t - t_c))


def ramp(k: int, slope: bool = True) -> Inputs:
    t = k * DT
    return Inputs({"u": RAMP_A + RAMP_B * t}, t, [{"u": RAMP_B}] if slope else [])


def test_located_events_with_a_polynomial_input_happen_where_the_exact_solution_has_them(end_stop):
    """rk4 with 10 substeps: located, with the ramp given as a polynomial, the run stays within 1e-7 of the
    exact solution (as the held case of examples/fmu/events.py does with a constant input); the same ramp
    held over each step, or the event at the step's end, are 1e-2 off."""
    worst = {}
    for events, slope in [("located", True), ("located", False), ("at-steps", True)]:
        sub = FMU(fmu=str(end_stop), events=events, integrator="rk4", substeps=10)
        err = 0.0
        for k in range(STEPS):
            sub.step(k * DT, DT, ramp(k, slope))
            err = max(err, abs(sub.derivatives()["y"][0] - ramp_exact((k + 1) * DT)))
        assert sub.events_handled == 1
        worst[events, slope] = err
    assert worst["located", True] < 1e-7 < 1e-3 < min(worst["located", False], worst["at-steps", True]), worst


@pytest.mark.parametrize("events", ["at-steps", "located"])
def test_save_step_restore_step_is_one_step_also_across_the_event(end_stop, events):
    """The step with the contact in it, repeated from a checkpoint: the same states, event indicators and
    events handled (restoring does not count its event iteration as an event), also in a fresh instance."""
    sub = FMU(fmu=str(end_stop), events=events, integrator="rk4", substeps=10)
    for k in range(14):  # up to t = 1.4; the stop is met at 1.41
        sub.step(k * DT, DT, ramp(k))
    before = snapshot(sub)
    saved = sub.save_state()
    sub.step(14 * DT, DT, ramp(14))
    once = snapshot(sub)
    assert sub.events_handled == 1 and once != before
    sub.restore_state(saved)
    assert snapshot(sub) == before
    sub.step(14 * DT, DT, ramp(14))
    assert snapshot(sub) == once
    fresh = FMU(fmu=str(end_stop), events=events, integrator="rk4", substeps=10)  # after a restart
    fresh.restore_state(saved)
    assert snapshot(fresh) == before
    fresh.step(14 * DT, DT, ramp(14))
    assert snapshot(fresh) == once
    for k in range(15, STEPS):
        sub.step(k * DT, DT, ramp(k))
        fresh.step(k * DT, DT, ramp(k))
        assert snapshot(fresh) == snapshot(sub)


def test_save_step_restore_step_is_one_step_with_a_polynomial_input(paper_a):
    sub = FMU(fmu=str(paper_a), integrator="rk4", substeps=2, start=X0)
    for k in range(5):
        sub.step(k * 0.1, 0.1, polynomial(k, 0.1))
    before, saved = snapshot(sub), sub.save_state()
    sub.step(0.5, 0.1, polynomial(5, 0.1))
    once = snapshot(sub)
    sub.restore_state(saved)
    assert snapshot(sub) == before
    sub.step(0.5, 0.1, polynomial(5, 0.1))
    assert snapshot(sub) == once
    # a checkpoint of time and states only (as written before the event state was saved) still restores
    sub.restore_state(np.array([before[0], *before[1]]).tobytes())
    assert snapshot(sub) == before
    with pytest.raises(ValueError, match="holds 6 numbers, got 3"):
        sub.restore_state(np.zeros(3).tobytes())

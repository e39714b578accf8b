"""The supplier classes of services/ with inputs that are polynomials over the step (``Inputs.at``).

For every class with inputs:

* held inputs (``Inputs(values, t)``, no derivatives, or a plain mapping) give, bit for bit, what the class
  computed before it read its inputs at the stage times: the integrator applied to the rhs with the input
  read once per step (copied below from the classes as they were);
* a polynomial input changes the step, and the step then follows the exact solution for that input to
  rk4's order: its local error is O(dt^5), so halving dt divides it by about 2^5 = 32 (held, the input's
  slope leaves an O(dt^2) error, a ratio of 4); for the LTI class the error is also held to the leading
  term of rk4's local error, dt^5 / 120 |x^(5)|, from its closed form;
* save_state, step, restore_state and the same step again give the same derivatives, state and top as one
  step, also in a fresh instance (as after a restart of the service).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from cosim_bus import Inputs, Subsystem
from cosim_bus.integrators import substeps
from cosim_bus.subsystem import MAX_INPUT_ORDER

from ..conftest import SERVICES, load_script

electric = load_script(SERVICES / "electric.py", "polynomial_inputs_electric")
mechanical = load_script(SERVICES / "mechanical.py", "polynomial_inputs_mechanical")
refrigeration = load_script(SERVICES / "refrigeration.py", "polynomial_inputs_refrigeration")
lti = load_script(SERVICES / "lti.py", "polynomial_inputs_lti")


# -- the step of each class as it was when its inputs were held (the reference of the held case) ----------
def held_stepped(sub: Any) -> Callable[[float, float, Any], None]:
    """services/electric.py _Stepped and services/refrigeration.py _Lumped: ``_advance(t, dt, float(u[name]))``."""
    name = sub.describe().inputs[0].name

    def step(t: float, dt: float, u: Any) -> None:
        v = float(u[name])
        sub._x = substeps(sub._integrate, lambda _t, x: sub._rhs(x, v), t, sub._x, dt, sub._substeps)
        for cache in ("_dp0", "_dm0"):
            if hasattr(sub, cache):
                setattr(sub, cache, None)

    return step


def held_body(sub: Any) -> Callable[[float, float, Any], None]:
    """services/mechanical.py _Body.step."""

    def step(t: float, dt: float, u: Any) -> None:
        F, n = float(u["F"]), sub._n

        def rhs(tt: float, x: np.ndarray) -> np.ndarray:
            return np.concatenate([x[n:], sub._accel(tt, x, F)])

        sub._x = substeps(sub._integrate, rhs, t, sub._x, dt, sub._substeps)
        sub._t = t + dt
        sub._a0 = None

    return step


def held_lti(sub: Any) -> Callable[[float, float, Any], None]:
    """services/lti.py LTI.step."""

    def step(t: float, dt: float, u: Any) -> None:
        bu = sub._B @ sub._u(u)
        sub._x = sub._integrate(lambda _t, x: sub._A @ x + bu, t, sub._x, dt)

    return step


# -- the models' right-hand sides with an input given as a function of time (for the exact solutions) ----
def rhs_stepped(sub: Any, u: Callable[[float], Any]) -> Callable[[float, np.ndarray], np.ndarray]:
    name = sub.describe().inputs[0].name
    return lambda t, x: sub._rhs(x, u(t)[name])


def rhs_body(sub: Any, u: Callable[[float], Any]) -> Callable[[float, np.ndarray], np.ndarray]:
    n = sub._n
    return lambda t, x: np.concatenate([x[n:], sub._accel(t, x, u(t)["F"])])


def rhs_lti(sub: Any, u: Callable[[float], Any]) -> Callable[[float, np.ndarray], np.ndarray]:
    return lambda t, x: sub._A @ x + sub._B @ sub._u(u(t))


@dataclass(frozen=True)
class Case:
    make: Callable[..., Subsystem]
    values: dict[str, float]  # the inputs at the step's start
    slopes: tuple[dict[str, float], ...]  # their derivatives there (the polynomial)
    held: Callable[[Any], Callable[[float, float, Any], None]]
    rhs: Callable[[Any, Callable[[float], Any]], Callable[[float, np.ndarray], np.ndarray]]
    dt: float  # a step at which rk4 is in its asymptotic range for this model


CASES = {
    "InductiveBranch": Case(lambda **kw: electric.InductiveBranch(**kw), {"v": 1.5}, ({"v": 2.0},),
                            held_stepped, rhs_stepped, 0.4),
    "InductiveBranch-diode": Case(lambda **kw: electric.InductiveBranch(diode=True, vd0=0.3, **kw), {"v": 1.5},
                                  ({"v": 2.0},), held_stepped, rhs_stepped, 0.4),
    "CapacitiveBranch-diode": Case(lambda **kw: electric.CapacitiveBranch(G_leak=0.3, diode=True, v0=0.2, **kw),
                                   {"i": 0.7}, ({"i": -1.0},), held_stepped, rhs_stepped, 0.4),
    "SpringChain": Case(lambda **kw: mechanical.SpringChain(d0=(0.1, 0.2), **kw), {"F": 2.0}, ({"F": 30.0},),
                        held_body, rhs_body, 0.04),
    "Load": Case(lambda **kw: mechanical.Load(**kw), {"F": -5.0}, ({"F": 40.0},), held_body, rhs_body, 0.1),
    "Evaporator": Case(lambda **kw: refrigeration.Evaporator(**kw), {"mdot": 3.0}, ({"mdot": 0.5},),
                       held_stepped, rhs_stepped, 0.5),
    "SuctionLine": Case(lambda **kw: refrigeration.SuctionLine(m0=10.0, **kw), {"p": 3.8}, ({"p": 0.5},),
                        held_stepped, rhs_stepped, 0.05),
    "LTI": Case(lambda **kw: lti.LTI(A=[[0, 1], [-4, -0.5]], B=[[0], [1]], C=[[1, 0]], x0=[1, 0], **kw),
                {"u1": 0.8}, ({"u1": 3.0},), held_lti, rhs_lti, 0.2),
    "LTI-MIMO": Case(lambda **kw: lti.LTI(A=[[-1, 0.5], [0.2, -2]], B=[[1, 0], [0.3, 1]], C=[[1, 0], [0, 1]],
                                          D=[[0, 0], [0, 0.5]], x0=[0.5, -1], **kw),
                     {"u1": 0.8, "u2": -0.3}, ({"u1": 3.0, "u2": 1.0}, {"u1": -2.0, "u2": 4.0}), held_lti, rhs_lti,
                     0.2),
}
# the held case also with the other integrators and substep counts the classes offer
VARIANTS = [{"integrator": "rk4"}, {"integrator": "euler"}, {"integrator": "heun"}]
SUBSTEPPED = {"InductiveBranch", "InductiveBranch-diode", "CapacitiveBranch-diode", "SpringChain", "Load",
              "Evaporator", "SuctionLine"}


def variants(name: str) -> list[dict[str, Any]]:
    out = list(VARIANTS)
    if name in SUBSTEPPED:
        out.append({"integrator": "heun", "substeps": 3})
    return out


def state(sub: Any) -> tuple[bytes, float, dict[str, list[float]], dict[str, float]]:
    ins = {p.name: 0.1 for p in sub.describe().inputs}
    x = np.asarray(getattr(sub, "_x", ()), dtype=float)  # the sources have a time only
    return x.tobytes(), getattr(sub, "_t", 0.0), sub.derivatives(), sub.top(ins)


def inputs_of_step(case: Case, k: int) -> dict[str, float]:
    return {n: v + 0.3 * math.sin(k + j) for j, (n, v) in enumerate(case.values.items())}


@pytest.mark.parametrize("name", CASES)
def test_the_classes_declare_polynomial_inputs_and_checkpoints(name):
    sub = CASES[name].make()
    assert sub.describe().input_order == MAX_INPUT_ORDER
    assert type(sub).offers_checkpoints()


@pytest.mark.parametrize("name", CASES)
def test_held_inputs_give_the_results_of_the_held_step_bit_for_bit(name):
    case = CASES[name]
    for params in variants(name):
        new, old, plain = case.make(**params), case.make(**params), case.make(**params)
        old_step = case.held(old)
        dt = case.dt / 4  # explicit Euler stays stable on every model
        for k in range(25):
            t, values = dt * k, inputs_of_step(case, k)
            new.step(t, dt, Inputs(values, t))
            old_step(t, dt, values)
            plain.step(t, dt, dict(values))  # a plain mapping is taken as held inputs
            assert state(new) == state(old) == state(plain), (params, k)


def one_step(case: Case, sub: Any, t0: float, dt: float, u: Inputs) -> np.ndarray:
    sub.step(t0, dt, u)
    return np.array(sub._x, dtype=float)


def exact(case: Case, t0: float, dt: float, u: Inputs) -> np.ndarray:
    sub = case.make()
    sol = solve_ivp(case.rhs(sub, u.at), (t0, t0 + dt), np.array(sub._x, dtype=float), method="DOP853",
                    rtol=1e-13, atol=1e-14)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("name", CASES)
def test_a_polynomial_input_is_followed_to_the_order_of_rk4(name):
    case, t0 = CASES[name], 0.3
    errors = {}
    for dt in (case.dt, case.dt / 2):
        u = Inputs(case.values, t0, case.slopes)
        ref = exact(case, t0, dt, u)
        poly = one_step(case, case.make(integrator="rk4"), t0, dt, u)
        held = one_step(case, case.make(integrator="rk4"), t0, dt, Inputs(case.values, t0))
        errors[dt] = (np.max(np.abs(poly - ref)), np.max(np.abs(held - ref)))
    (poly_1, held_1), (poly_2, held_2) = errors[case.dt], errors[case.dt / 2]
    assert poly_1 < held_1 / 100  # the polynomial is used: far closer than the held input
    assert poly_1 / poly_2 > 20, errors  # O(dt^5): about 32
    assert 3 < held_1 / held_2 < 5, errors  # held: O(dt^2) from the input's slope, 4


@pytest.mark.parametrize("name", ["LTI", "LTI-MIMO"])
def test_the_lti_step_is_within_the_leading_error_term_of_rk4(name):
    """x(t0 + dt) in closed form: the augmented state (x, u, u', u'') obeys a linear system without input.
    rk4 matches the Taylor series through dt^4, so its error is dt^5 / 120 |x^(5)(t0)| to leading order."""
    case, t0 = CASES[name], 0.3
    sub = case.make(integrator="rk4")
    A, B, x0 = sub._A, sub._B, sub._x.copy()
    n, m = B.shape
    p = len(case.slopes)
    u = Inputs(case.values, t0, case.slopes)
    derivs = [np.array([u.derivative(k, j) for k in sub._inputs]) for j in range(p + 1)]
    big = np.zeros((n + (p + 1) * m, n + (p + 1) * m))  # x' = A x + B u, u^(j)' = u^(j+1), u^(p)' = 0
    big[:n, :n], big[:n, n:n + m] = A, B
    for j in range(p):
        big[n + j * m:n + (j + 1) * m, n + (j + 1) * m:n + (j + 2) * m] = np.eye(m)
    x5 = np.linalg.matrix_power(A, 5) @ x0 + sum(np.linalg.matrix_power(A, 4 - j) @ B @ derivs[j]
                                                 for j in range(p + 1))
    closed = (expm(big * case.dt) @ np.concatenate([x0, *derivs]))[:n]
    step = one_step(case, sub, t0, case.dt, u)
    leading = case.dt**5 / 120 * np.max(np.abs(x5))
    assert np.max(np.abs(step - closed)) < 1.5 * leading
    assert np.max(np.abs(step - exact(case, t0, case.dt, u))) < 1.5 * leading  # scipy agrees with the closed form


def test_a_model_rk4_integrates_exactly_is_exact_with_the_polynomial_input():
    """C v' = i(t) (no leak, no diode): rk4 is Simpson's rule here, exact for i linear or quadratic in t."""
    t0, dt, C = 0.3, 0.4, 2.0
    for slopes in ([{"i": -1.0}], [{"i": -1.0}, {"i": 3.0}]):
        sub = electric.CapacitiveBranch(C=C, R_s=0.2, v0=0.25)
        sub.step(t0, dt, Inputs({"i": 0.7}, t0, slopes))
        di, ddi = slopes[0]["i"], (slopes[1]["i"] if len(slopes) > 1 else 0.0)
        closed = 0.25 + (0.7 * dt + di * dt**2 / 2 + ddi * dt**3 / 6) / C
        assert sub.derivatives()["v"] == [] and sub._x[0] == pytest.approx(closed, rel=1e-15, abs=1e-15)


# -- checkpoints ------------------------------------------------------------------------------------------
SOURCES = {"CurrentSource": lambda: electric.CurrentSource(I1=0.5, order=3),
           "VoltageSource": lambda: electric.VoltageSource(V1=0.2, phi=0.3)}


@pytest.mark.parametrize("name", [*CASES, *SOURCES])
def test_save_step_restore_step_is_one_step(name):
    case = CASES.get(name)
    make = case.make if case is not None else SOURCES[name]

    def poly(k: int) -> Inputs:
        if case is None:
            return Inputs({}, 0.05 * k)
        return Inputs(inputs_of_step(case, k), 0.05 * k, case.slopes)

    sub = make()
    assert type(sub).offers_checkpoints()
    for k in range(5):
        sub.step(0.05 * k, 0.05, poly(k))
    before = state(sub)  # top() before saving fills the classes' caches of the state
    saved = sub.save_state()
    sub.step(0.25, 0.05, poly(5))
    once = state(sub)
    assert once != before
    sub.restore_state(saved)
    assert state(sub) == before
    sub.step(0.25, 0.05, poly(5))
    assert state(sub) == once
    fresh = make()  # as after a restart of the service
    fresh.restore_state(saved)
    assert state(fresh) == before
    fresh.step(0.25, 0.05, poly(5))
    assert state(fresh) == once
    for k in range(6, 10):  # and they go on alike
        sub.step(0.05 * k, 0.05, poly(k))
        fresh.step(0.05 * k, 0.05, poly(k))
        assert state(fresh) == state(sub)


def test_a_restored_body_keeps_its_time():
    """Load's external force F0 sin(w t) depends on the body's own time, which the state must carry."""
    sub = mechanical.Load()
    for k in range(7):
        sub.step(0.1 * k, 0.1, Inputs({"F": 1.0}, 0.1 * k))
    fresh = mechanical.Load()
    fresh.restore_state(sub.save_state())
    assert fresh._t == sub._t == pytest.approx(0.7) and fresh.top({"F": 0.0}) == sub.top({"F": 0.0})
    with pytest.raises(ValueError, match="holds 3 numbers, got 2"):
        fresh.restore_state(np.zeros(2).tobytes())

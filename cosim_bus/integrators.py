"""One-step explicit integrators a supplier may use inside ``step`` (numpy only).

Each takes ``f(t, x) -> x'`` and returns x(t + dt). f is called at the integrator's stage times (euler: t;
heun: t, t + dt; rk4: t, t + dt/2 twice, t + dt; :func:`substeps`: those of each substep), so inputs read
with ``u.at(t)`` inside f are evaluated at the stage times: polynomial inputs (a class that declares
``input_order``) vary over the step as the coordinator sent them, held inputs give the same values at
every stage. An f that closes over values read once holds them over the step.

:class:`Stepped` is a base for a subsystem x' = f(x, u) of one input port, stepped this way.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from .subsystem import Inputs, Subsystem

__all__ = ["euler", "heun", "rk4", "INTEGRATORS", "get_integrator", "substeps", "Stepped"]

FloatArray = NDArray[np.float64]
Rhs = Callable[[float, FloatArray], FloatArray]
Integrator = Callable[[Rhs, float, FloatArray, float], FloatArray]


def euler(f: Rhs, t: float, x: FloatArray, dt: float) -> FloatArray:
    """Explicit (forward) Euler, first order."""
    return x + dt * f(t, x)


def heun(f: Rhs, t: float, x: FloatArray, dt: float) -> FloatArray:
    """Heun's method (explicit trapezoid), second order."""
    k1 = f(t, x)
    k2 = f(t + dt, x + dt * k1)
    return x + 0.5 * dt * (k1 + k2)


def rk4(f: Rhs, t: float, x: FloatArray, dt: float) -> FloatArray:
    """Classical Runge-Kutta, fourth order."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


INTEGRATORS: dict[str, Integrator] = {"euler": euler, "heun": heun, "rk4": rk4}


def substeps(integrator: Integrator, f: Rhs, t: float, x: FloatArray, dt: float, n: int) -> FloatArray:
    """x(t + dt) by ``n`` equal steps of ``integrator`` (for a model stiffer than the macro step)."""
    h = dt / n
    for k in range(n):
        x = integrator(f, t + k * h, x, h)
    return x


def get_integrator(name: str) -> Integrator:
    """The integrator called ``name``; ``ValueError`` listing the choices otherwise."""
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise ValueError(f"unknown integrator {name!r}; choose one of {', '.join(INTEGRATORS)}") from None


class Stepped(Subsystem):
    """Base of a subsystem whose state ``self._x`` obeys x' = f(x, u) for one input port u, advanced by the
    supplier's integrator ``substeps`` times per macro step.

    A subclass sets ``self._x``, implements ``_rhs(x, u) -> x'`` and steps with ``self._advance(t, dt, u,
    name)``, which reads input ``name`` at the integrator's stage times (``u.at``); it may then declare
    ``input_order`` in its description. :meth:`save_state` / :meth:`restore_state` keep ``self._x``: a
    subclass with more state, or with caches of it, extends them.
    """

    def __init__(self, integrator: str, substeps: int) -> None:
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps!r}")
        self._integrate = get_integrator(integrator)
        self._substeps = int(substeps)
        self._x = np.zeros(0)

    def _rhs(self, x: FloatArray, u: float) -> FloatArray:
        raise NotImplementedError

    def _advance(self, t: float, dt: float, u: Mapping[str, float], name: str) -> None:
        inputs = u if isinstance(u, Inputs) else Inputs(u, t)  # a plain mapping: held
        self._x = substeps(self._integrate, lambda tau, x: self._rhs(x, float(inputs.at(tau)[name])), t, self._x,
                           dt, self._substeps)

    def save_state(self) -> bytes:
        return self._x.tobytes()

    def restore_state(self, data: bytes) -> None:
        self._x = np.frombuffer(data, dtype=float).copy()

"""One-step explicit integrators a supplier may use inside ``step`` (numpy only).

Each takes ``f(t, x) -> x'`` and returns x(t + dt). Inputs are held by the caller (closed over in f).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["euler", "heun", "rk4", "INTEGRATORS", "get_integrator", "substeps"]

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

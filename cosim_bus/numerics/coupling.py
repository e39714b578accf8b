"""How the boundary values vary over a macro step: polynomials through past values, and the fixed point
of an iterated step (numpy only).

Holding z over the step caps the coupled scheme at first order whatever integrator the subsystems use.
The coupling forms replace the held value by a polynomial in time (docs/algorithm.md, "Coupling"):

* **extrapolate**: the polynomial through z_k, z_(k-1), ..., z_(k-p) (no extra round trip);
* **iterate**: the polynomial through z_(k-p+1), ..., z_k and a guess of z_(k+1); the step is repeated
  from a checkpoint until the guess is the z_(k+1) the fast loop finds. :class:`FixedPoint` accelerates
  that iteration (secant for one unknown, Anderson for several), with safeguards.

The subsystems receive a polynomial as its value and derivatives at t_k (:func:`taylor`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["taylor", "evaluate", "FixedPoint"]

FloatArray = NDArray[np.float64]


def taylor(taus: Sequence[float], values: FloatArray, dt: float) -> FloatArray:
    """Derivatives at t_k of the polynomial through the points (t_k + tau_i dt, values_i).

    Parameters
    ----------
    taus : sequence of float, length k
        Distinct times of the points, in units of dt from t_k (0 is t_k, -1 the step before, 1 the next).
    values : (k, n) array
        The values at those times, one row per point.
    dt : float
        The macro step, s.

    Returns
    -------
    (k - 1, n) array
        Row j - 1 holds d^j w / dt^j at t_k, j = 1..k-1 (no rows for a single point: held).
    """
    tau = np.asarray(taus, dtype=float)
    w = np.atleast_2d(np.asarray(values, dtype=float))
    k = len(tau)
    if k == 0 or w.shape[0] != k:
        raise ValueError(f"need one row of values per time, got {w.shape[0]} rows for {k} times")
    if k == 1:
        return np.zeros((0, w.shape[1]))
    V = np.vander(tau, k, increasing=True)  # V[i, j] = tau_i^j
    a = np.linalg.solve(V, w)  # coefficients in tau
    scale: FloatArray = np.array([math.factorial(j) / dt**j for j in range(1, k)])
    return a[1:] * scale[:, None]


def evaluate(value: FloatArray, derivatives: FloatArray, h: float) -> FloatArray:
    """The Taylor polynomial ``value + sum_j derivatives[j-1] h^j / j!`` at offset ``h`` (s) from t_k."""
    out = np.array(value, dtype=float)
    for j, row in enumerate(derivatives, start=1):
        out = out + row * (h**j / math.factorial(j))
    return out


class FixedPoint:
    """Guesses for the fixed point v = G(v) of an iterated step, one pass at a time.

    Each pass evaluates G at a guess; :meth:`next` takes (v, G(v)) and returns the next guess: the
    Anderson extrapolation over the last ``memory`` passes (for one unknown the secant step), or the plain
    fixed-point step G(v) where acceleration is not safe:

    * an accelerated step longer than ``reach`` times the plain step (a secant through a nearly flat
      residual, or onto another branch of the function), or not finite;
    * after a pass whose residual grew ``blowup`` times or more: the history is dropped and the iteration
      goes on from the plain step. (A residual that grows less is kept: where the plain step overshoots,
      G' < -1 in some direction, only the extrapolation over the passes converges.)

    Parameters
    ----------
    scale : (n,) array
        Size of each unknown, for the convergence test |G(v) - v| <= tol * scale (elementwise).
    tol : float
        Relative tolerance of the fixed point.
    memory : int
        Passes the Anderson step looks back over (1: secant).
    reach : float
        The longest accelerated step, in plain steps.
    blowup : float
        The growth of the residual over one pass that drops the history.
    """

    def __init__(self, scale: FloatArray, tol: float, memory: int = 2, reach: float = 8.0,
                 blowup: float = 5.0) -> None:
        self.scale = np.maximum(1.0, np.abs(np.asarray(scale, dtype=float)))
        self.tol = tol
        self.memory = memory
        self.reach = reach
        self.blowup = blowup
        self._v: list[FloatArray] = []
        self._g: list[FloatArray] = []
        self.accelerated = 0  # passes whose guess was an accelerated step
        self.last_residual = math.inf

    def residual(self, v: FloatArray, gv: FloatArray) -> float:
        """max |G(v) - v| / scale."""
        return float(np.max(np.abs(gv - v) / self.scale)) if len(v) else 0.0

    def converged(self, v: FloatArray, gv: FloatArray) -> bool:
        return self.residual(v, gv) <= self.tol

    def next(self, v: FloatArray, gv: FloatArray) -> FloatArray:
        """The next guess after the pass that gave G(v) = ``gv``."""
        v = np.asarray(v, dtype=float)
        gv = np.asarray(gv, dtype=float)
        res = self.residual(v, gv)
        if res > self.blowup * self.last_residual:  # the last guess made things much worse: start afresh
            self._v, self._g = [], []
        self.last_residual = res
        self._v.append(v)
        self._g.append(gv)
        del self._v[:-(self.memory + 1)], self._g[:-(self.memory + 1)]
        plain = gv
        if len(self._v) < 2:
            return plain
        R = np.array([g - x for x, g in zip(self._v, self._g)])  # residuals, oldest first
        G = np.array(self._g)
        dR = (R[1:] - R[:-1]).T  # (n, m)
        dG = (G[1:] - G[:-1]).T
        gamma, *_ = np.linalg.lstsq(dR / self.scale[:, None], R[-1] / self.scale, rcond=1e-12)
        guess: FloatArray = gv - dG @ gamma
        step, plain_step = guess - v, gv - v
        if not np.all(np.isfinite(guess)):
            return plain
        if float(np.max(np.abs(step) / self.scale)) > self.reach * max(float(np.max(np.abs(plain_step) /
                                                                                   self.scale)), 1e-300):
            return plain
        self.accelerated += 1
        return guess

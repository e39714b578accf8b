"""Error control of the macro step (docs/algorithm.md, "Error control"): the local error estimate of step
doubling, and a PI step-size controller (Gustafsson's, in the form of Hairer and Wanner).

Step doubling takes a step of h, then the same step as two of h / 2 from the same state; the difference
of the two results, over Richardson's 2^p - 1 for a scheme of order p, estimates the local error of the half
steps. The error is controlled per unit step: a step is kept when its estimate, scaled by
``atol + rtol |value|``, is below h / unit (one second by default), so that the local errors add up to at
most the tolerance per second of the run; each step's error is its own, and their sum bounds the global
error from above where the coupled dynamics damp what an earlier step left.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["LocalError", "doubling_error", "PIController"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LocalError:
    """One step's estimate: ``norm`` <= 1 keeps it (per unit step, in units of the tolerance)."""

    norm: float
    delta: FloatArray  # |half - full| per value, in the values' units
    worst: int  # the value that dominates ``norm``


def doubling_error(full: FloatArray, half: FloatArray, before: FloatArray, atol: float, rtol: float, h: float,
                   order: int, unit: float = 1.0) -> LocalError:
    """The estimate of a step of ``h`` from its result ``full`` and the result ``half`` of its two half steps,
    the values before it being ``before`` (all of shape (n,)), for a scheme of ``order`` p.

    ``delta = |half - full| / (2^p - 1)``, ``norm = max_i delta_i / (atol + rtol max(|half_i|, |before_i|))
    * unit / h``; a non-finite difference gives an infinite norm.
    """
    delta = np.abs(np.asarray(half, dtype=float) - np.asarray(full, dtype=float)) / (2.0 ** max(order, 1) - 1)
    scale = atol + rtol * np.maximum(np.abs(half), np.abs(before))
    ratio = delta / scale
    if not ratio.size:
        return LocalError(0.0, delta, -1)
    if not np.all(np.isfinite(ratio)):
        return LocalError(float("inf"), delta, int(np.flatnonzero(~np.isfinite(ratio))[0]))
    worst = int(np.argmax(ratio))
    return LocalError(float(ratio[worst]) * unit / h, delta, worst)


@dataclass
class PIController:
    """The next step size from the last estimates: ``h * safety * err^(-alpha) * err_prev^beta``, within
    [min_factor, max_factor] of h (after a rejection, no larger than h), alpha = 0.7 / p and beta = 0.4 / p
    for an error that grows as h^p per unit step."""

    order: int
    safety: float = 0.9
    min_factor: float = 0.2
    max_factor: float = 5.0
    previous: float = 1e-4  # the last accepted norm (a small value before the first)

    def accepted(self, h: float, norm: float) -> float:
        """After a step of h kept with ``norm``: the next step."""
        p = max(self.order, 1)
        norm = max(norm, 1e-10)
        factor = self.safety * norm ** (-0.7 / p) * self.previous ** (0.4 / p)
        self.previous = norm
        return h * min(self.max_factor, max(self.min_factor, factor))

    def rejected(self, h: float, norm: float) -> float:
        """After a step of h refused with ``norm`` > 1: the step to try instead."""
        p = max(self.order, 1)
        factor = self.safety * norm ** (-1.0 / p) if np.isfinite(norm) else self.min_factor
        return h * min(1.0, max(self.min_factor, factor))

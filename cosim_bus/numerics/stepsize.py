"""Error control of the macro step (docs/algorithm.md, "Error control"): the local error estimate of step
doubling, and a PI step-size controller (Gustafsson's, in the form of Hairer and Wanner).

Step doubling takes a step of h, then the same step as two of h / 2 from the same state; the difference
of the two results, over Richardson's 2^p - 1 for a scheme of order p, estimates the local error of the half
steps. The error is controlled per unit step: a step is kept when its estimate, scaled by
``atol + rtol |value|``, is below h / unit (one second by default), so that the local errors add up to at
most the tolerance per second of the run; each step's error is its own, and their sum bounds the global
error from above where the coupled dynamics damp what an earlier step left.

The defect estimate costs no pass. For the iterated coupling it is Milne's device: the first pass steps the
subsystems with the extrapolated polynomial (the predictor), the kept pass with the polynomial through the
step's own end value (the corrector), and the difference of their results, times :func:`milne_factor`,
estimates the corrector's local error. For the extrapolated (and held) coupling it is the defect between the
polynomial's value at the step's end and the value the step settled on, turned into the mean error of the
inputs over the step (:func:`mean_over_step`): an error of what the subsystems were given, in the boundary
variables' (and linked outputs') units. Neither sees a subsystem's own integration error.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["LocalError", "doubling_error", "defect_error", "milne_factor", "mean_over_step", "PIController"]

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


def _scaled(delta: FloatArray, before: FloatArray, after: FloatArray, atol: float, rtol: float,
            per: float) -> LocalError:
    scale = atol + rtol * np.maximum(np.abs(after), np.abs(before))
    with np.errstate(invalid="ignore"):
        ratio = delta / scale
    known = ~np.isnan(delta)  # a value with no estimate (an output no polynomial predicts)
    if not np.any(known):
        return LocalError(0.0, np.where(known, delta, 0.0), -1)
    if not np.all(np.isfinite(ratio[known])):
        return LocalError(float("inf"), delta, int(np.flatnonzero(known & ~np.isfinite(ratio))[0]))
    worst = int(np.flatnonzero(known)[np.argmax(ratio[known])])
    return LocalError(float(ratio[worst]) / per, np.where(known, delta, 0.0), worst)


@functools.cache
def milne_factor(p: int) -> float:
    """|C_c / (C_p - C_c)| for a polynomial of degree p over a step: the predictor through the p + 1 past
    values (nodes 0, -1, ..., -p in steps), the corrector through the p past values 0, ..., -(p - 1) and the
    step's end 1, each C the mean over the step of its interpolation error's node polynomial. It turns the
    difference of their results into the corrector's error (1/6 for p = 1, 1/10 for p = 2)."""
    tau = np.polynomial.Polynomial([0.0, 1.0])
    pred = math.prod((tau + i for i in range(p + 1)), start=np.polynomial.Polynomial([1.0]))
    corr = (tau - 1) * math.prod((tau + i for i in range(p)), start=np.polynomial.Polynomial([1.0]))
    cp, cc = (float(f.integ()(1.0) - f.integ()(0.0)) for f in (pred, corr))
    return abs(cc / (cp - cc))


@functools.cache
def mean_over_step(p: int) -> float:
    """The mean over a step of the error of a polynomial of degree p extrapolated from the nodes 0, -1, ...,
    -p, over its value at the step's end (1/2 held, 5/12 for p = 1): the error of the inputs over the step
    from the defect at its end."""
    tau = np.polynomial.Polynomial([0.0, 1.0])
    node = math.prod((tau + i for i in range(p + 1)), start=np.polynomial.Polynomial([1.0]))
    return float((node.integ()(1.0) - node.integ()(0.0)) / node(1.0))


def defect_error(predicted: FloatArray, found: FloatArray, before: FloatArray, atol: float, rtol: float,
                 h: float, factor: float, unit: float | None = 1.0) -> LocalError:
    """The defect estimate of a step of ``h``: ``delta = factor |found - predicted|`` per value (NaN where
    nothing was predicted: no estimate), scaled as :func:`doubling_error` does; per unit step (``unit``
    seconds) or, with ``unit`` None, per step."""
    delta = factor * np.abs(np.asarray(found, dtype=float) - np.asarray(predicted, dtype=float))
    return _scaled(delta, np.asarray(before, dtype=float), np.asarray(found, dtype=float), atol, rtol,
                   1.0 if unit is None else h / unit)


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

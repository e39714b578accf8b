"""Error control of the macro step: the driver of a run under ``[run] rtol`` / ``atol`` (docs/algorithm.md,
"Error control"), a small loop over the :class:`~.stepper.Stepper` in the shape of ``solve_ivp``.

Each step is taken, its error estimated (:mod:`cosim_bus.numerics.stepsize`), and kept or taken back:

* ``estimator = "doubling"``: the step of h, then the same step as two of h / 2 from the subsystems'
  checkpoints; the half steps are kept (each a row) when their estimate is within the tolerance per unit step;
* ``estimator = "defect"``: the step once; iterate compares its first pass with its last (Milne's device),
  extrapolate and hold the inputs' polynomial at the step's end with the value the step settled on. Where
  a subsystem keeps no checkpoints nothing can be taken back: the estimate only sets the next step
  ("prediction only"), and a step over the tolerance is counted (``steps_over_tolerance``).

A PI controller sets the next step, within ``dt_min`` .. ``dt_max``; with ``output_interval`` the steps land
on every output time and only those rows are written. :class:`StepLog` keeps what the steps came to, for
summary.json, with a fixed step too (the free defect estimate, as information).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import Run
from ..errors import NumericalError
from ..numerics.stepsize import LocalError, PIController, defect_error, doubling_error, mean_over_step, milne_factor
from ..protocol.messages import MAX_ATTEMPTS
from .stepper import Stepper, StepResult

__all__ = ["StepLog", "ErrorControl", "defect_values", "MAX_REJECTIONS"]

FloatArray = NDArray[np.float64]
#: the rejected steps summary.json lists (the count is complete)
MAX_REJECTIONS = 1000
#: prediction only: the first step, as a fraction of run.dt
FIRST_WITHOUT_CHECKPOINTS = 1e-3
#: (row, written): every step kept goes through it; ``written`` is False for a row between output times
Emit = Callable[[list[float], bool], None]


class StepLog:
    """What a run's steps came to: their lengths, their error estimates, the steps redone.

    ``of`` says what the estimate is of: ``"outputs"`` (the outputs and boundary variables: the sum of the
    kept steps' local errors, a bound of the global error) or ``"inputs"`` (the defect of a held or
    extrapolated coupling: the largest mean error of the inputs the subsystems were given over a step).
    """

    def __init__(self, of: str = "outputs") -> None:
        self.of = of
        self.lengths: list[float] = []  # of the steps kept under error control (each half of a doubled step)
        self.rejected = 0
        self.rejections: list[dict[str, Any]] = []  # the first MAX_REJECTIONS: t, dt tried, estimate / tol, value
        self.over = 0  # prediction only: steps kept although their estimate exceeded the tolerance
        self.total: FloatArray | None = None  # "outputs": the sum per value; "inputs": the largest per value
        self.last = math.nan  # the last step's estimate (largest over the values)

    def kept(self, delta: FloatArray, *lengths: float) -> None:
        self.lengths += lengths
        if self.total is None:
            self.total = delta.copy()
        elif self.of == "outputs":
            self.total = self.total + delta
        else:
            self.total = np.fmax(self.total, delta)
        self.last = float(np.max(delta)) if delta.size else math.nan

    def refused(self, t: float, h: float, est: LocalError, name: str) -> None:
        self.rejected += 1
        if len(self.rejections) < MAX_REJECTIONS:
            self.rejections.append({"t": t, "dt": h, "estimate_over_tol": est.norm, "dominated_by": name})

    def smallest(self) -> float:
        return min(self.lengths) if self.lengths else math.nan

    def largest(self) -> float:
        return max(self.lengths) if self.lengths else math.nan

    def median(self) -> float:
        return float(np.median(self.lengths)) if self.lengths else math.nan

    def estimate_max(self) -> float:
        """The largest estimate over the run (of outputs: the sums only grow, so it is the final one)."""
        return float(np.max(self.total)) if self.total is not None and self.total.size else math.nan

    def estimate_final(self) -> float:
        """The estimate at the end: of the outputs, the sum so far; of the inputs, the last step's."""
        return self.estimate_max() if self.of == "outputs" else self.last


def defect_values(loop: Stepper, result: StepResult, degree: int) -> tuple[FloatArray, FloatArray, float]:
    """(predicted, found, factor) of the step just taken (before it is accepted), as [z, y] vectors: the
    defect estimate is ``factor * |found - predicted|`` (NaN where nothing predicts a value). ``degree`` is the
    polynomial's before the step (:meth:`~.coupling.Coupling.degree`)."""
    coupling = loop.coupling
    assert coupling is not None and loop.sent is not None
    found = np.concatenate([result.z, loop.y])
    nz = len(result.z)
    if coupling.name == "iterate" and result.first is not None:  # Milne: the first pass against the last
        return result.first, found, milne_factor(coupling.order) if degree >= coupling.order else 1.0
    w = coupling.predicted(loop.sent.ps)
    predicted = np.full(found.shape, np.nan)
    predicted[:nz] = w[:nz]
    predicted[nz + coupling.linked] = w[nz:]
    if coupling.name == "iterate":  # settled at its first pass: its guess was the end value; the rest agrees
        unlinked = np.isnan(predicted)
        predicted[unlinked] = found[unlinked]
        return predicted, found, milne_factor(coupling.order) if degree >= coupling.order else 1.0
    return predicted, found, mean_over_step(degree)


def kind_of_estimate(estimator: str, coupling: str) -> str:
    """What a run's error estimate is of (:class:`StepLog`)."""
    return "outputs" if estimator == "doubling" or coupling == "iterate" else "inputs"


class ErrorControl:
    """Runs the steps of one run under error control.

    Parameters
    ----------
    co
        The coordinator (its settings, after the handshake).
    loop
        The run's stepper, started.
    emit
        Called with every step kept (its row) and whether that row is written (an output time).
    estimator
        ``"doubling"`` or ``"defect"``.
    repeat
        Every subsystem can redo a step from its checkpoint (else: prediction only).
    """

    def __init__(self, co: Any, loop: Stepper, emit: Emit, log: StepLog, estimator: str, repeat: bool,
                 progress: Callable[[int, int], None] | None = None) -> None:
        self.co, self.loop, self.emit, self.log, self.progress = co, loop, emit, log, progress
        self.run: Run = co.config.run
        self.estimator, self.repeat = estimator, repeat
        coordinator = co.config.coordinator
        self.order = 1 if coordinator.coupling == "hold" else coordinator.coupling_order + 1
        self.max_passes = coordinator.coupling_max_passes
        self.control = PIController(self.order)
        plan = loop.plan
        self.nz = len(plan.boundary)
        self.names = [f"z.{b}" for b in plan.boundary] + list(plan.outputs)
        self.per_unit = log.of == "outputs"  # an output error per unit step; an input error per step
        self.t, self.k, self.attempt = 0.0, 0, 0
        self.h = min(self.run.dt, self.run.dt_max, self.run.t_end)
        if not repeat:  # nothing can be taken back: start 1,000 times shorter (the first step is held) and grow
            self.h = max(self.h * FIRST_WITHOUT_CHECKPOINTS, self.run.dt_min)
        self.i = 1  # the next output time's index

    # where the next step goes ------------------------------------------------------------------------
    def _target(self) -> float:
        run = self.run
        if not run.output_interval:
            return run.t_end
        near = 1e-12 * max(1.0, run.t_end)
        while run.output_time(self.i) <= self.t + near and run.output_time(self.i) < run.t_end:
            self.i += 1
        return run.output_time(self.i)

    def _fit(self) -> tuple[float, float | None]:
        """The next step's length and, where it lands on an output time or t_end, that time."""
        h = min(self.h, self.run.dt_max)
        target = self._target()
        left = target - self.t
        if left <= h * (1 + 1e-9):
            return left, target
        if left < 1.5 * h:
            return left / 2, None  # two steps to the target rather than a sliver at the end
        return h, None

    def _written(self, t: float) -> bool:
        run = self.run
        return not run.output_interval or abs(t - self._target()) <= 1e-12 * max(1.0, run.t_end)

    def _sliding(self) -> bool:  # at the end of the pass just taken
        return not self.loop.last_saturated and self.loop.on_surface()

    # the loop -------------------------------------------------------------------------------------
    def drive(self) -> int:
        """Every step to t_end. Returns the steps kept.

        Raises
        ------
        NumericalError
            When a step of dt_min cannot meet the tolerance: naming the time, the estimate and the value that
            dominates it.
        """
        run = self.run
        while run.t_end - self.t > 1e-12 * run.t_end:
            if self.attempt + 2 * self.max_passes >= MAX_ATTEMPTS:
                raise NumericalError(f"the step from t = {self.t:.6g} s was redone shorter {self.log.rejected} "
                                     f"times in all and its error estimate still exceeds the tolerance (now h = "
                                     f"{self.h:.3g} s); loosen rtol / atol or raise run.dt_min", step=self.k)
            h, end = self._fit()
            if self.estimator == "doubling":
                self._doubled(h, end)
            else:
                self._single(h, end)
            if self.progress is not None:
                self.progress(int(1000 * self.t / run.t_end), 1000)
        return self.k

    def _doubled(self, h: float, end: float | None) -> None:
        loop, t, k = self.loop, self.t, self.k
        before = loop.snapshot()
        values_before = np.concatenate([loop.z, loop.y])
        off = not self.loop.on_surface()
        loop.begin(k, t, h, attempt=self.attempt, repeatable=True, end=end)  # the whole step
        whole = loop.step(k)
        full = np.concatenate([whole.z, loop.y])
        reaching = off or not self._sliding()
        loop.restore(before)
        # its first half, redone (after the whole step's passes: iterate takes several)
        loop.begin(k, t, h / 2, attempt=loop.attempt + 1, repeatable=True)
        halved = loop.step(k)
        used = loop.attempt  # the last attempt at step k
        first = loop.accept(k, halved)
        loop.begin(k + 1, t + h / 2, h / 2, repeatable=True, end=end)  # its second half
        second_step = loop.step(k + 1)
        half = np.concatenate([second_step.z, loop.y])
        if reaching or not self._sliding():
            # the reaching phase (s not 0 at one of the step's ends, the fast loop cut to eps0): z jumps or
            # moves by n Newton steps a macro step, however long the step, so its values are not an error of
            # the step; the outputs' are
            full[: self.nz], half[: self.nz] = values_before[: self.nz], values_before[: self.nz]
        est = doubling_error(full, half, values_before, self.run.atol, self.run.rtol, h, self.order)
        if est.norm <= 1.0 or h <= self.run.dt_min * (1 + 1e-9):
            if est.norm > 1.0:
                loop.restore(before)
                loop.k, loop.t = k, t  # the step that failed is the one in progress
                raise self._cannot_meet(est, h, k)
            second = loop.accept(k + 1, second_step)
            self.emit(first, self._written(first[0]))
            self.emit(second, self._written(second[0]))
            self.log.kept(est.delta, h / 2, h / 2)
            self.k, self.t, self.attempt = k + 2, second[0], 0
            self.h = self.control.accepted(h, est.norm)
        else:
            loop.restore(before)  # the subsystems are two steps on: the next attempt redoes step k
            self.log.refused(t, h, est, self._name(est))
            self.attempt = used + 1
            self.h = max(self.control.rejected(h, est.norm), self.run.dt_min)

    def _single(self, h: float, end: float | None) -> None:
        loop, t, k = self.loop, self.t, self.k
        assert loop.coupling is not None
        before = loop.snapshot() if self.repeat else None
        values_before = np.concatenate([loop.z, loop.y])
        off = not loop.on_surface(self.run.tol)
        loop.begin(k, t, h, attempt=self.attempt, repeatable=self.repeat, end=end)
        degree = loop.coupling.degree()
        result = loop.step(k)
        predicted, found, factor = defect_values(loop, result, degree)
        if off or loop.last_saturated:  # the reaching phase: z's moves are the sliding law's, not an error
            predicted[: self.nz] = found[: self.nz]
        est = defect_error(predicted, found, values_before, self.run.atol, self.run.rtol, h, factor,
                           1.0 if self.per_unit else None)
        at_min = h <= self.run.dt_min * (1 + 1e-9)
        if est.norm <= 1.0 or at_min or before is None:
            if est.norm > 1.0 and before is not None:
                loop.restore(before)
                loop.k, loop.t = k, t  # the step that failed is the one in progress
                raise self._cannot_meet(est, h, k)
            row = loop.accept(k, result)
            self.emit(row, self._written(row[0]))
            self.log.kept(est.delta, h)
            self.k, self.t, self.attempt = k + 1, row[0], 0
            if est.norm > 1.0:  # prediction only: kept as it is, the next step shorter
                self.log.over += 1
                if at_min:
                    raise self._cannot_meet(est, h, k + 1, kept=True)
                self.h = max(self.control.rejected(h, est.norm), self.run.dt_min)
            else:
                self.h = self.control.accepted(h, est.norm)
        else:
            loop.restore(before)
            self.log.refused(t, h, est, self._name(est))
            self.attempt = loop.attempt + 1
            self.h = max(self.control.rejected(h, est.norm), self.run.dt_min)

    # failures -------------------------------------------------------------------------------------
    def _name(self, est: LocalError) -> str:
        return self.names[est.worst] if 0 <= est.worst < len(self.names) else "?"

    def _cannot_meet(self, est: LocalError, h: float, k: int, kept: bool = False) -> NumericalError:
        worst = self._name(est)
        who = (f"boundary variable {worst[2:]}" if worst.startswith("z.") else
               f"output {worst} of subsystem {worst.split('.')[0]}")
        run = self.run
        per = "per unit step " if self.per_unit else ""
        return NumericalError(
            f"the error estimate {est.delta[est.worst]:.3g} of {who} over a step of {h:.3g} s (run.dt_min) is "
            f"{est.norm:.3g} times what atol = {run.atol:g}, rtol = {run.rtol:g} allow there {per}"
            f"({self.estimator} estimate): the tolerance cannot be met"
            + ("; the step is kept (no subsystem could redo it)" if kept else "")
            + "; loosen rtol / atol or lower run.dt_min", step=k,
            subsystem=None if worst.startswith("z.") else worst.split(".")[0])

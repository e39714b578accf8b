"""The coupling forms: how the boundary values z (and the outputs that feed inputs) vary over a step.

One small class per form behind one interface, as ``[coordinator] coupling`` chooses it:

* :class:`Hold`: z held over the step (the paper's scheme, first order);
* :class:`Extrapolate`: the polynomial of degree ``coupling_order`` through the last values (one pass);
* :class:`Iterate`: the polynomial through the last values and a guess of the step's end value; the step
  is repeated from the subsystems' checkpoints until the guess is the value the fast loop finds.

The coordinator loop asks :meth:`Coupling.begin` for the first pass of a step, :meth:`Coupling.again`
after each pass for another one (or None to keep it), and tells :meth:`Coupling.accept` the values the
step ended with. The numerics are :mod:`cosim_bus.numerics.coupling`.

The signals w are z followed by the outputs that feed some input (ordinary links); a subsystem's inputs
are u = offset + Gw w, so their Taylor derivatives are Gw times those of w.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config import CoordinatorSettings
from ..numerics.coupling import FixedPoint, evaluate, taylor
from ..protocol import DescribeReply
from .plan import Plan, SubsystemPlan

__all__ = ["Pass", "HELD", "Coupling", "Hold", "Extrapolate", "Iterate", "make_coupling", "coupling_problems",
           "stability_note", "extrapolation_warning"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pass:
    """One evaluation of a step by every subsystem.

    ``derivatives`` (p, len(w)): d^j w / dt^j at t_k, j = 1..p (None: held). ``start``: where the fast
    loop starts (z_k when None). ``resend``: the subsystems to step again on a repeated pass (the others'
    steps do not depend on the guess), None for all.
    """

    attempt: int = 0
    derivatives: FloatArray | None = None
    start: FloatArray | None = None
    repeatable: bool = False
    resend: frozenset[str] | None = None


#: The pass of a held step (no polynomial, the fast loop from z_k, not repeatable).
HELD = Pass()


class Coupling:
    """The interface of a coupling form, and what they share: the history of w at the step boundaries."""

    name = "hold"

    def __init__(self, settings: CoordinatorSettings, plan: Plan, dt: float) -> None:
        self.order = settings.coupling_order if self.name != "hold" else 0
        self.dt = dt
        self.nz = len(plan.boundary)
        self.linked = np.flatnonzero(np.any(np.vstack([sp.Gy for sp in plan.subsystems] or
                                                       [np.zeros((0, len(plan.outputs)))]) != 0, axis=0))
        # u = offset + Gw w for each subsystem
        self._gw = {sp.name: np.hstack([sp.Gz, sp.Gy[:, self.linked]]) for sp in plan.subsystems}
        self.history: list[FloatArray] = []  # w at t_k, t_(k-1), ... (newest first)
        self.passes = 0  # subsystem step evaluations, repeats counted (per step of the whole system)
        self.defects: list[float] = []  # |z_(k+1) - z the subsystems were given at t_(k+1)|, per step
        self.max_defect = 0.0
        self.unconverged = 0  # steps kept when the iteration did not converge within its passes

    def signals(self, z: FloatArray, y: FloatArray) -> FloatArray:
        """w = [z, y of the linked outputs]."""
        return np.concatenate([z, y[self.linked]])

    def input_derivatives(self, sp: SubsystemPlan, derivatives: FloatArray) -> list[list[float]]:
        """d^j u / dt^j at t_k of the inputs of ``sp`` (one row per j) from those of w."""
        return (derivatives @ self._gw[sp.name].T).tolist()  # type: ignore[no-any-return]

    def begin(self, k: int, z: FloatArray, y: FloatArray) -> Pass:
        """The first pass of step k from (z_k, y_k)."""
        if not self.history:
            self.history = [self.signals(z, y)]
        self.passes += 1
        return self._first(k, z)

    def _first(self, k: int, z: FloatArray) -> Pass:
        return HELD

    def again(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray, saturated: bool) -> Pass | None:
        """After a pass of step k: the next pass, or None to keep this one."""
        return None

    def accept(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray) -> None:
        """Step k ended with (z_(k+1), y_(k+1)) from the pass ``sent``."""
        end = self._given_at_end(sent)
        defect = float(np.max(np.abs(z_new - end))) if len(z_new) else 0.0
        self.defects = [*self.defects[-49:], defect]
        self.max_defect = max(self.max_defect, defect)
        self.history = [self.signals(z_new, y_new), *self.history][: self.order + 1]

    def _given_at_end(self, sent: Pass) -> FloatArray:
        """z at t_(k+1) as the subsystems were given it in pass ``sent``."""
        z_k = self.history[0][: self.nz]
        if sent.derivatives is None:
            return z_k
        return evaluate(z_k, sent.derivatives[:, : self.nz], self.dt)

    def defect_growth(self, window: int) -> str:
        """How the connection defect grew over the last ``window`` steps (for a diverging run's message); ""
        when it did not grow (z then ran away at a rate the polynomial foresaw: the defect is not the cause)."""
        d = self.defects[-window - 1:]
        if len(d) < 2 or not d[-1] > d[0]:
            return ""
        return f"the connection defect |z_(k+1) - z given at t_(k+1)| went from {d[0]:.3g} to {d[-1]:.3g} over " \
               f"the last {len(d) - 1} steps"


class Hold(Coupling):
    """z held over the step: the paper's scheme, bit for bit (first order in dt).

    It keeps no history: the defect of a held step is |z_(k+1) - z_k|, and nothing else is needed on the
    path of every step."""

    name = "hold"
    _z: FloatArray

    def begin(self, k: int, z: FloatArray, y: FloatArray) -> Pass:
        self.passes += 1
        self._z = z
        return HELD

    def accept(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray) -> None:
        if len(z_new):
            self.max_defect = max(self.max_defect, float(np.max(np.abs(z_new - self._z))))


class Extrapolate(Coupling):
    """z over step k is the polynomial through z_k, z_(k-1), ..., z_(k-p): one pass, no extra round trip.

    The first steps use the degree the history allows; the fast loop starts from the polynomial's value at
    t_(k+1).
    """

    name = "extrapolate"

    def _first(self, k: int, z: FloatArray) -> Pass:
        q = min(self.order, len(self.history) - 1)
        if q == 0:
            return HELD
        D = taylor([-float(i) for i in range(q + 1)], np.array(self.history[: q + 1]), self.dt)
        return Pass(derivatives=D)


class Iterate(Coupling):
    """z over step k is the polynomial through z_(k-p+1), ..., z_k and a guess of z_(k+1); each pass steps
    every subsystem from its checkpoint with the current guess and runs the fast loop, until the guess
    moves less than ``coupling_tol`` (relative to max(1, |z|)). :class:`FixedPoint` makes the guesses.

    A pass whose fast loop ended saturated (z still being brought onto the sliding surface, the reaching
    phase) is kept as it is: there is no fixed point to find yet.
    """

    name = "iterate"

    def __init__(self, settings: CoordinatorSettings, plan: Plan, dt: float) -> None:
        super().__init__(settings, plan, dt)
        self.tol = settings.coupling_tol
        self.max_passes = settings.coupling_max_passes
        # a repeated pass steps again only the subsystems whose inputs depend on the guess
        self.resend = frozenset(sp.name for sp in plan.subsystems if sp.inputs)
        self._guess: FloatArray | None = None
        self._fp: FixedPoint | None = None

    def _pass(self, z: FloatArray, guess: FloatArray, attempt: int) -> Pass:
        q = min(self.order, len(self.history))
        points = np.array([guess, *self.history[:q]])
        D = taylor([1.0] + [-float(i) for i in range(q)], points, self.dt)
        return Pass(attempt=attempt, derivatives=D, start=None if attempt == 0 else guess[: self.nz].copy(),
                    repeatable=True,
                    resend=None if attempt == 0 else self.resend)

    def _first(self, k: int, z: FloatArray) -> Pass:
        # the guess: the polynomial through the past values, at t_(k+1) (held at the first step)
        q = min(self.order, len(self.history) - 1)
        w = self.history[0]
        if q > 0:
            D = taylor([-float(i) for i in range(q + 1)], np.array(self.history[: q + 1]), self.dt)
            w = evaluate(w, D, self.dt)
        self._guess = w
        self._fp = FixedPoint(w, self.tol, memory=2)
        return self._pass(z, w, 0)

    def again(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray, saturated: bool) -> Pass | None:
        assert self._guess is not None and self._fp is not None
        got = self.signals(z_new, y_new)
        if saturated or self._fp.converged(self._guess, got):
            return None
        if sent.attempt + 1 >= self.max_passes:
            self.unconverged += 1
            return None
        self._guess = self._fp.next(self._guess, got)
        self.passes += 1
        return self._pass(z_new, self._guess, sent.attempt + 1)


FORMS: dict[str, type[Coupling]] = {"hold": Hold, "extrapolate": Extrapolate, "iterate": Iterate}


def make_coupling(settings: CoordinatorSettings, plan: Plan, dt: float) -> Coupling:
    """The coupling form ``settings.coupling`` for the run."""
    return FORMS[settings.coupling](settings, plan, dt)


def coupling_problems(settings: CoordinatorSettings, plan: Plan,
                      descriptions: Mapping[str, DescribeReply]) -> list[str]:
    """What keeps the subsystems from serving the coupling form (empty: they can), one line each."""
    form = settings.coupling
    if form == "hold":
        return []
    problems = []
    p = settings.coupling_order
    for sp in plan.subsystems:
        if not sp.inputs:
            continue  # a source: nothing to receive, and its steps do not depend on the guess
        caps = descriptions[sp.name].capabilities
        if caps.input_order < p:
            problems.append(
                f"subsystem.{sp.name}: coupling = \"{form}\" with coupling_order = {p} sends its inputs as "
                f"polynomials of degree {p}, but {sp.name} uses inputs of order {caps.input_order} at most "
                f"(its describe(): input_order); set coordinator.coupling_order = {caps.input_order}"
                if caps.input_order >= 1 else
                f"subsystem.{sp.name}: coupling = \"{form}\" sends its inputs as polynomials over the step, but "
                f"{sp.name} holds its inputs (its describe() declares no input_order); use coordinator.coupling "
                "= \"hold\", or ask its supplier to read the inputs with u.at(t) and declare input_order")
        if form == "iterate" and not caps.repeat:
            problems.append(
                f"subsystem.{sp.name}: coupling = \"iterate\" repeats each step from a checkpoint, but {sp.name} "
                "cannot save and restore its state (its class implements no save_state / restore_state); use "
                "coordinator.coupling = \"extrapolate\" or \"hold\"")
    return problems


#: lambda / dt at and above which extrapolation of each order kept the paper's cases converging
#: (examples/paper: fig6c and fig9b with Heun and RK4; docs/algorithm.md, "Coupling", has the table).
STABLE_RATIO = {1: 2.0, 2: 5.0, 3: 5.0, 4: 5.0}


def stability_note(settings: CoordinatorSettings, dt: float) -> str:
    """Why an extrapolated coupling may have diverged: lambda against dt (docs/algorithm.md gives the region)."""
    ratio = settings.lam / dt
    need = STABLE_RATIO[settings.coupling_order]
    return (f"coupling = \"extrapolate\" feeds the connection defect back through its polynomial and was stable "
            f"on the paper's cases only for lambda >= {need:g} dt at order {settings.coupling_order} (here lambda / "
            f"dt = {ratio:.3g}; docs/algorithm.md, \"Coupling\"); use coupling = \"iterate\", raise lambda or "
            "lower dt")


def extrapolation_warning(settings: CoordinatorSettings, dt: float) -> str:
    """A line for the start of a run whose extrapolated coupling lies outside the measured stable region."""
    if settings.coupling != "extrapolate" or settings.lam / dt >= STABLE_RATIO[settings.coupling_order]:
        return ""
    return "warning: " + stability_note(settings, dt)



"""The coupling forms: how the boundary values z (and the outputs that feed inputs) vary over a step.

One small class per form behind one interface, as ``[coordinator] coupling`` chooses it:

* :class:`Hold`: z held over the step (the paper's scheme, first order);
* :class:`Extrapolate`: the polynomial of degree ``coupling_order`` through the last values (one pass);
* :class:`Iterate`: the polynomial through the last values and a guess of the step's end value; the step
  is repeated from the subsystems' checkpoints until the guess is the value the fast loop finds. Its first
  step finds the values at p - 1 points inside the step as well (start-up passes over a part of the step),
  so that it, too, has the polynomial of degree p: the order of the scheme is not lost at its start.

The coordinator loop asks :meth:`Coupling.begin` for the first pass of a step, :meth:`Coupling.again`
after each pass for another one (or None to keep it), and tells :meth:`Coupling.accept` the values the
step ended with. The numerics are :mod:`cosim_bus.numerics.coupling`.

The signals w are z followed by the outputs that feed some input (ordinary links); a subsystem's inputs
are u = offset + Gw w, so their Taylor derivatives are Gw times those of w.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import CoordinatorParams
from ..numerics.coupling import FixedPoint, evaluate, taylor
from ..protocol import DescribeReply
from ..protocol.messages import MAX_ATTEMPTS
from .plan import Plan, SubsystemPlan

__all__ = ["Pass", "HELD", "Coupling", "Hold", "Extrapolate", "Iterate", "make_coupling", "coupling_problems",
           "STABLE_RATIO", "startup_sweeps", "sources_that_cannot_repeat"]

#: lambda / dt at and above which extrapolation of each order kept the paper's cases converging
#: (examples/paper: fig6c and fig9b with Heun and RK4; docs/algorithm.md, "Coupling", has the table).
STABLE_RATIO = {1: 2.0, 2: 5.0, 3: 5.0, 4: 5.0}

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pass:
    """One evaluation of a step by every subsystem.

    ``derivatives`` (p, len(w)): d^j w / dt^j at t_k, j = 1..p (None: held). ``start``: where the fast
    loop starts (z_k when None). ``resend``: the subsystems to step again on a repeated pass (the others'
    steps do not depend on the guess), None for all. ``repeatable``: the subsystems with inputs keep the
    state from before the step, to repeat it; with ``sources`` the sources too. ``span``: the pass steps
    over span times the step's length from t_k (a start-up pass, to a point inside the step, when below 1);
    the pass a step keeps has span 1.
    """

    attempt: int = 0
    derivatives: FloatArray | None = None
    start: FloatArray | None = None
    repeatable: bool = False
    resend: frozenset[str] | None = None
    sources: bool = False
    span: float = 1.0


#: The pass of a held step (no polynomial, the fast loop from z_k, not repeatable).
HELD = Pass()


class Coupling:
    """The interface of a coupling form, and what they share: the history of w at the step boundaries."""

    name = "hold"

    def __init__(self, settings: CoordinatorParams, plan: Plan, dt: float, sources_repeat: bool = False) -> None:
        self.order = settings.coupling_order if self.name != "hold" else 0
        self.dt = dt
        self.nz = len(plan.boundary)
        self.linked = np.flatnonzero(np.any(np.vstack([sp.Gy for sp in plan.subsystems] or
                                                       [np.zeros((0, len(plan.outputs)))]) != 0, axis=0))
        # u = offset + Gw w for each subsystem
        self._gw = {sp.name: np.hstack([sp.Gz, sp.Gy[:, self.linked]]) for sp in plan.subsystems}
        self.history: list[FloatArray] = []  # w at t_k, t_(k-1), ... (newest first)
        self.times: list[float] = []  # their times, in steps (k, k - 1, ...; start-up points in between)
        self.frac = 1.0  # the length of the step in progress, in steps (below 1 for a last step onto t_end)
        self.passes = 0  # subsystem step evaluations, repeats counted (per step of the whole system)
        self.defects: list[float] = []  # |z_(k+1) - z the subsystems were given at t_(k+1)|, per step
        self.max_defect = 0.0
        self.unconverged = 0  # steps kept when the iteration did not converge within its passes
        self.startup_passes = 0  # passes of a start-up over parts of a first step (part of ``passes``)

    def signals(self, z: FloatArray, y: FloatArray) -> FloatArray:
        """w = [z, y of the linked outputs]."""
        return np.concatenate([z, y[self.linked]])

    def input_derivatives(self, sp: SubsystemPlan, derivatives: FloatArray) -> list[list[float]]:
        """d^j u / dt^j at t_k of the inputs of ``sp`` (one row per j) from those of w."""
        return (derivatives @ self._gw[sp.name].T).tolist()  # type: ignore[no-any-return]

    def begin(self, k: int, z: FloatArray, y: FloatArray, frac: float = 1.0, attempt: int = 0,
              repeatable: bool = False) -> Pass:
        """The first pass of step k from (z_k, y_k); the step is ``frac`` steps long (1 but for a shorter last
        step, or under error control). ``attempt`` and ``repeatable`` (every subsystem keeping its state, to
        redo the step): under error control, where a step is taken again, halved or shorter."""
        self.frac = frac
        if not self.history:
            self.history, self.times = [self.signals(z, y)], [float(k)]
        self.passes += 1
        first = self._first(k, z, attempt)
        if attempt or repeatable:
            first = dataclasses.replace(first, attempt=attempt, repeatable=True, sources=True)
        return first

    #: what the form keeps between two steps
    STATE = ("history", "times", "frac", "passes", "defects", "max_defect", "unconverged", "startup_passes")

    def state_between_steps(self) -> dict[str, Any]:
        """The form's state between two steps (for a coordinator that resumes)."""
        return {name: getattr(self, name) for name in self.STATE}

    def load_state_between_steps(self, saved: dict[str, Any]) -> None:
        for name in self.STATE:
            setattr(self, name, saved[name])

    def save(self) -> tuple[Any, ...]:
        """What :meth:`load` restores: the history and the defects, as they are before a step."""
        return self.history, self.times, list(self.defects), self.max_defect

    def load(self, saved: tuple[Any, ...]) -> None:
        """The history and the defects as :meth:`save` found them (a step taken back)."""
        self.history, self.times, defects, self.max_defect = saved
        self.defects = list(defects)

    def _first(self, k: int, z: FloatArray, attempt: int = 0) -> Pass:
        return HELD

    def again(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray, saturated: bool) -> Pass | None:
        """After a pass of step k: the next pass, or None to keep this one."""
        return None

    def past(self, k: int, q: int) -> tuple[list[float], FloatArray]:
        """The newest q + 1 values of w and their times in steps from t_k (0, then negative)."""
        return [t - self.times[0] for t in self.times[: q + 1]], np.array(self.history[: q + 1])

    def accept(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray) -> None:
        """Step k ended with (z_(k+1), y_(k+1)) from the pass ``sent``."""
        end = self._given_at_end(sent)
        defect = float(np.max(np.abs(z_new - end))) if len(z_new) else 0.0
        self.defects = [*self.defects[-49:], defect]
        self.max_defect = max(self.max_defect, defect)
        self._remember(k, z_new, y_new)

    def _remember(self, k: int, z_new: FloatArray, y_new: FloatArray) -> None:
        self.history = [self.signals(z_new, y_new), *self.history][: self.order + 1]
        self.times = [self.times[0] + self.frac, *self.times][: self.order + 1]

    def _given_at_end(self, sent: Pass) -> FloatArray:
        """z at t_(k+1) as the subsystems were given it in pass ``sent``."""
        z_k = self.history[0][: self.nz]
        if sent.derivatives is None:
            return z_k
        return evaluate(z_k, sent.derivatives[:, : self.nz], self.dt * self.frac)

    def predicted(self, sent: Pass) -> FloatArray:
        """w at t_(k+1) as the subsystems were given it in pass ``sent``: the polynomial's value at the step's
        end (w_k where held), for the defect estimate."""
        w_k = self.history[0]
        if sent.derivatives is None:
            return w_k
        return evaluate(w_k, sent.derivatives, self.dt * self.frac)

    def degree(self) -> int:
        """The degree of the polynomial the next step extrapolates (what the history allows, at most the
        order)."""
        return min(self.order, len(self.history) - 1) if self.history else 0

    def defect_growth(self, window: int) -> tuple[float, float, int] | None:
        """How the connection defect grew over the last ``window`` steps: (first, last, steps), for a diverging
        run's message; None when it did not grow (z then ran away at a rate the polynomial foresaw: the defect
        is not the cause)."""
        d = self.defects[-window - 1:]
        if len(d) < 2 or not d[-1] > d[0]:
            return None
        return float(d[0]), float(d[-1]), len(d) - 1


class Hold(Coupling):
    """z held over the step: the paper's scheme, bit for bit (first order in dt).

    It keeps no history: the defect of a held step is |z_(k+1) - z_k|, and nothing else is needed on the
    path of every step."""

    name = "hold"
    _z: FloatArray
    _w: FloatArray

    def predicted(self, sent: Pass) -> FloatArray:
        return self._w

    def degree(self) -> int:
        return 0

    def begin(self, k: int, z: FloatArray, y: FloatArray, frac: float = 1.0, attempt: int = 0,
              repeatable: bool = False) -> Pass:
        self.passes += 1
        self._z, self._w = z, self.signals(z, y)
        return HELD if not (attempt or repeatable) else Pass(attempt=attempt, repeatable=True, sources=True)

    def accept(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray) -> None:
        if len(z_new):
            self.max_defect = max(self.max_defect, float(np.max(np.abs(z_new - self._z))))


class Extrapolate(Coupling):
    """z over step k is the polynomial through z_k, z_(k-1), ..., z_(k-p): one pass, no extra round trip.

    The first steps use the degree the history allows; the fast loop starts from the polynomial's value at
    t_(k+1).
    """

    name = "extrapolate"

    def _first(self, k: int, z: FloatArray, attempt: int = 0) -> Pass:
        q = min(self.order, len(self.history) - 1)
        if q == 0:
            return HELD
        return Pass(derivatives=taylor(*self.past(k, q), self.dt))


class Iterate(Coupling):
    """z over step k is the polynomial through z_(k-p+1), ..., z_k and a guess of z_(k+1); each pass steps
    every subsystem from its checkpoint with the current guess and runs the fast loop, until the guess
    moves less than ``coupling_tol`` (relative to max(1, |z|)). :class:`FixedPoint` makes the guesses.

    A pass whose fast loop ended saturated (z still being brought onto the sliding surface, the reaching
    phase) is kept as it is: there is no fixed point to find yet.

    **Start-up.** With no past values (the first step), a polynomial of degree p >= 2 needs p - 1 more
    points. Those are taken inside the step, at t_k + i dt / p (i = 1..p-1): a sweep is p passes from the
    checkpoint over i / p of the step (the last over the whole step), all with the polynomial through z_k
    and the guesses at the p points, each running the fast loop at its end; the sweeps repeat until the
    guesses are the values found. Without it the first step's polynomial would be
    linear, its local error O(dt^3), and the scheme third order whatever p (measured:
    ``examples/paper/accuracy.py --coupling``). It needs every subsystem, sources included, to repeat steps
    (``sources_repeat``); otherwise, or when a start-up pass ends saturated (an inconsistent start: there
    is no order to keep yet), the step starts as the later ones do, with the degrees the history allows.
    """

    name = "iterate"

    def __init__(self, settings: CoordinatorParams, plan: Plan, dt: float, sources_repeat: bool = False) -> None:
        super().__init__(settings, plan, dt, sources_repeat)
        self.tol = settings.coupling_tol
        self.max_passes = settings.coupling_max_passes
        # a repeated pass steps again only the subsystems whose inputs depend on the guess
        self.resend = frozenset(sp.name for sp in plan.subsystems if sp.inputs)
        self.sources_repeat = sources_repeat or len(self.resend) == len(plan.subsystems)
        self._guess: FloatArray | None = None
        self._fp: FixedPoint | None = None
        self._base = 0  # the attempt of the step's first plain pass
        self._startup: _Startup | None = None
        self.max_sweeps = startup_sweeps(settings)

    def _pass(self, guess: FloatArray, attempt: int, k: int, whole: bool = False) -> Pass:
        q = min(self.order, len(self.history))
        taus, past = self.past(k, q - 1)
        D = taylor([self.frac, *taus], np.vstack([guess, past]), self.dt)
        return Pass(attempt=attempt, derivatives=D, start=None if attempt == 0 else guess[: self.nz].copy(),
                    repeatable=True, resend=None if attempt == 0 or whole else self.resend, sources=whole)

    def _first(self, k: int, z: FloatArray, attempt: int = 0) -> Pass:
        if self.order >= 2 and len(self.history) == 1 and self.sources_repeat and self.max_sweeps >= 1 and \
                not attempt:
            self._startup = _Startup(self.history[0], self.order, self.tol, self.frac)
            self.startup_passes += 1
            return self._startup.pass_(self, 0)
        return self._plain_first(k, attempt)

    def _plain_first(self, k: int, attempt: int) -> Pass:
        # the guess: the polynomial through the past values, at t_(k+1) (held at the first step)
        q = min(self.order, len(self.history) - 1)
        w = self.history[0]
        if q > 0:
            w = evaluate(w, taylor(*self.past(k, q), self.dt), self.dt * self.frac)
        self._guess, self._base = w, attempt
        self._fp = FixedPoint(w, self.tol, memory=2)
        return self._pass(w, attempt, k, whole=attempt > 0)

    def again(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray, saturated: bool) -> Pass | None:
        got = self.signals(z_new, y_new)
        if self._startup is not None:
            return self._startup_again(k, sent, got, saturated)
        assert self._guess is not None and self._fp is not None
        if saturated or self._fp.converged(self._guess, got):
            return None
        if sent.attempt + 1 - self._base >= self.max_passes:
            self.unconverged += 1
            return None
        self._guess = self._fp.next(self._guess, got)
        self.passes += 1
        return self._pass(self._guess, sent.attempt + 1, k)

    def _startup_again(self, k: int, sent: Pass, got: FloatArray, saturated: bool) -> Pass | None:
        st = self._startup
        assert st is not None
        if saturated and sent.span < 1.0:  # the reaching phase: start as a later step does
            self._startup = None
            self.passes += 1
            return self._plain_first(k, sent.attempt + 1)
        done = st.took(got)
        if done is not None and (done or saturated or st.sweeps >= self.max_sweeps):
            self.unconverged += not (done or saturated)
            return None
        self.passes += 1
        self.startup_passes += 1
        return st.pass_(self, sent.attempt + 1)

    def accept(self, k: int, sent: Pass, z_new: FloatArray, y_new: FloatArray) -> None:
        st, self._startup = self._startup, None
        super().accept(k, sent, z_new, y_new)
        if st is not None and st.found is not None:  # the points inside the step join the history
            p = st.p
            self.history = [self.history[0], *st.found[-2::-1], *self.history[1:]][: self.order + 1]
            self.times = [self.times[0], *(self.times[1] + self.frac * i / p for i in range(p - 1, 0, -1)),
                          *self.times[1:]][: self.order + 1]


class _Startup:
    """The sweeps of an iterated first step (see :class:`Iterate`): the guesses of w at t_k + i dt / p,
    i = 1..p, and the values the fast loop found there in the sweep under way.

    The first sweep goes point by point: each pass's value joins the polynomial the next pass extrapolates
    (held for the first). Its values are the first guesses; from there on every pass of a sweep has the
    polynomial through the same guesses, and :class:`FixedPoint` takes the sweep's values to the next."""

    def __init__(self, w0: FloatArray, p: int, tol: float, frac: float = 1.0) -> None:
        self.w0, self.p, self.tol = w0, p, tol
        self.spans = [i / p for i in range(1, p + 1)]  # of the step (the pass's span)
        self.taus = [frac * s for s in self.spans]  # in steps (the polynomial's unit)
        self.guess = np.tile(w0, (p, 1))
        self.fp: FixedPoint | None = None
        self.got: list[FloatArray] = []
        self.sweeps = 0
        self.found: FloatArray | None = None  # the values of the last complete sweep

    def pass_(self, it: Iterate, attempt: int) -> Pass:
        """The pass to the next point of the sweep."""
        i = len(self.got)
        if self.sweeps == 0:  # point by point: through z_k and the values found so far, extrapolated
            taus, pts = [0.0, *self.taus[:i]], np.vstack([self.w0, *self.got])
            D = taylor(taus, pts, it.dt)
            self.guess[i] = evaluate(self.w0, D, self.taus[i] * it.dt)
        else:
            D = taylor([0.0, *self.taus], np.vstack([self.w0, self.guess]), it.dt)
        return Pass(attempt=attempt, derivatives=D if len(D) else None,
                    start=None if attempt == 0 else self.guess[i, : it.nz].copy(),
                    repeatable=True, resend=None, sources=True, span=self.spans[i])

    def took(self, got: FloatArray) -> bool | None:
        """After a pass: None while the sweep goes on; at its end whether the guesses were the values found
        (and, when not, the next guesses)."""
        self.got.append(got)
        if len(self.got) < self.p:
            return None
        found = np.array(self.got)
        self.got, self.sweeps, self.found = [], self.sweeps + 1, found
        if self.fp is None:  # the first sweep gave the first guesses
            self.fp = FixedPoint(found.ravel(), self.tol, memory=2 * self.p)
            self.guess = found
            return False
        if self.fp.converged(self.guess.ravel(), found.ravel()):
            return True
        self.guess = self.fp.next(self.guess.ravel(), found.ravel()).reshape(found.shape)
        return False


FORMS: dict[str, type[Coupling]] = {"hold": Hold, "extrapolate": Extrapolate, "iterate": Iterate}


def make_coupling(settings: CoordinatorParams, plan: Plan, dt: float, sources_repeat: bool = False,
                  startup: bool = True) -> Coupling:
    """The coupling form ``settings.coupling`` for the run (``sources_repeat``: the subsystems without inputs
    can repeat steps too; ``startup``: iterate's first step may start up over parts of it, which error control,
    starting with short steps anyway, does without)."""
    form = FORMS[settings.coupling](settings, plan, dt, sources_repeat)
    if not startup and isinstance(form, Iterate):
        form.max_sweeps = 0
    return form


def coupling_problems(settings: CoordinatorParams, plan: Plan,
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


def startup_sweeps(settings: CoordinatorParams) -> int:
    """The most sweeps an iterated first step's start-up may take: ``coupling_max_passes``, fewer so that its
    attempts leave the step's plain passes room under the protocol's bound on attempts (0: no start-up)."""
    return min(settings.coupling_max_passes,
               (MAX_ATTEMPTS - settings.coupling_max_passes) // max(settings.coupling_order, 1))


def sources_that_cannot_repeat(plan: Plan, descriptions: Mapping[str, DescribeReply]) -> list[str]:
    """The subsystems without inputs that cannot repeat steps: a start-up, which steps them again over parts of
    the first step, is not possible with them."""
    return [sp.name for sp in plan.subsystems if not sp.inputs and not descriptions[sp.name].capabilities.repeat]

"""The macro step of the coordinator, as one public object (the shape of scipy's ``OdeSolver``).

:class:`Stepper` owns the state of a run between steps: the boundary variables z, the subsystems' latest
output derivatives d, top values T and outputs y, s and g, and the state (steps accepted) the subsystems
are at. Its interface, in the order a driver calls it::

    row = stepper.start(z0)          # t = 0: s, g and y at (x_0, z_0)
    stepper.begin(k)                 # point A of step k: its first pass's step requests, sent at once
    result = stepper.step(k)         # every pass of step k, the fast loop (point B) at the end of each
    row = stepper.accept(k, result)  # the step becomes the state; the divergence monitor looks at it

Numerical and subsystem failures raise (:mod:`cosim_bus.errors`), naming the step and, where one can be
named, the subsystem; the driver (:meth:`Coordinator.run`) turns them into the run's status. The z-query
forms (:mod:`.zforms`) use the state and :meth:`Stepper.outputs`, :meth:`Stepper.query`,
:meth:`Stepper.absorb`, :meth:`Stepper.largest_share_of_s`, :meth:`Stepper.fast_loop` and
:meth:`Stepper.finish`; the coupling forms (:mod:`.coupling`) give each pass its polynomial.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import Settings
from ..errors import DivergenceError, NumericalError, SingularJacobianError, SubsystemError
from ..numerics import fd_steps
from ..numerics.control import StepRecord, growing
from ..protocol import DescribeReply, StepReply, StepRequest, TopReply, TopRequest, pack
from .coupling import HELD, Coupling, Pass
from .exchange import Exchange
from .plan import Plan, SubsystemPlan
from .zforms import make_form
from .zquery import Windows, absorb, check_finite, stencil

__all__ = ["Stepper", "StepResult", "Sent", "SteppedRun"]

FloatArray = NDArray[np.float64]


class SteppedRun(Protocol):
    """What a stepper needs of the run it steps (the coordinator, after its handshake)."""

    @property
    def run_id(self) -> str: ...

    @property
    def exchange(self) -> Exchange: ...  # every message to the subsystems goes through it

    @property
    def config(self) -> Settings: ...

    @property
    def descriptions(self) -> Mapping[str, DescribeReply]: ...


@dataclass(frozen=True, slots=True)
class StepResult:
    """What one macro step came to, before it is accepted."""

    z: FloatArray  # z_(k+1)
    remnant: float  # max ||J^-1 R|| of the step's last fast loop
    passes: int  # passes of the step (1 unless the coupling form repeats it)
    first: FloatArray | None = None  # [z, y] after the step's first pass, where it took more than one


@dataclass(slots=True)
class Sent:
    """The step requests of one pass of a step, as sent, and the transport's handle for their replies."""

    requests: dict[str, bytes]
    h: FloatArray  # the finite-difference steps at the fast loop's start
    w: FloatArray  # the window half-widths at the fast loop's start
    handle: Any  # None: not sent yet (a transport without send/collect)
    yc: FloatArray  # the outputs the windows of linked subsystems are centered on (predicted y_(k+1))
    wy: FloatArray  # the windows' half-widths along those outputs
    ps: Pass  # the pass (its coupling polynomial)
    start: FloatArray  # where the fast loop starts: z_k, or the coupling's value at t_(k+1)
    kept: dict[str, Any]  # replies of the previous pass, for the subsystems not stepped again




class Stepper:
    """The per-step state of one run: the latest derivatives, top values and outputs."""

    def __init__(self, co: SteppedRun, plan: Plan, coupling: Coupling | None = None) -> None:
        self.co = co
        self.coupling = coupling  # None: a stepper that only queries (no step is taken)
        self.exchange = co.exchange
        self.plan = plan
        self.maps = plan.maps
        settings = co.config.coordinator
        self.n, self.eps0, self.s_limit, self.fd = settings.n, settings.eps0, settings.s_limit, settings.fd_step
        self.run = co.config.run
        self.dt = co.config.run.dt  # the nominal step (the last one is shorter where t_end is not a multiple)
        self.h = self.dt  # the length of the step in progress
        self.k = 0  # the step in progress (its index in the protocol)
        self.t = 0.0  # the time the step in progress starts at
        self.t_next = 0.0  # ... and ends at
        m = len(plan.outputs)
        self.d = np.concatenate([np.asarray(co.descriptions[sp.name].initial[j], dtype=float)
                                 for sp in plan.subsystems for j in range(len(sp.outputs))]
                                or [np.zeros(0)])
        self.T = np.zeros(m)
        self.y = np.zeros(m)
        self.state = 0
        self.queried = [sp for sp in plan.subsystems if sp.queried]
        self.unlinked = {sp.name for sp in plan.subsystems if not np.any(sp.Gy)}  # inputs from z alone
        # outputs whose value is the top value (order 0) rather than the first derivative entry
        self.zero_order = plan.orders == 0
        off = np.concatenate([[0], np.cumsum(plan.orders)])[:-1]
        self.y_from_d = np.where(self.zero_order, 0, off)
        self.s = np.zeros(len(plan.boundary))
        self.g = np.zeros(len(plan.boundary))
        for sp in plan.subsystems:
            check_finite(self.d[sp.d_slice], sp, "its initial derivatives", 0)
        # the window form's state (empty in the exact form); fixed for the run: who gets a window, and who
        # evaluates y^(q) at the fast loop's start in its step reply
        self.win = Windows(plan, settings, self.dt, self.queried,
                           {n: d.capabilities for n, d in co.descriptions.items()})
        self.windowed_names = self.win.names
        self.early_names = {sp.name for sp in self.queried if not np.any(sp.Gy) and sp.name not in self.win.names}
        self.form = make_form(self)  # how the fast loop gets y^(q): exact, window, or window on floats
        self.moved: FloatArray | None = None  # the largest |z_(k+1) - start| over the passes of this step
        self.last_res: Any = None
        self.last_saturated = False
        self.replies: dict[str, Any] = {}  # the step replies of the last pass
        self.last_dTdz: FloatArray | None = None
        self.history: list[StepRecord] = []
        self.diverge_window, self.diverge_growth = settings.diverge_window, settings.diverge_growth
        self.tol = co.config.run.tol
        self.z = plan.z0.copy()  # z at the last accepted step
        self.sent: Sent | None = None  # the pass of the step in progress, as sent
        self.attempt = 0  # the pass of the step in progress (0: its first)

    # values -----------------------------------------------------------------------------------------
    def outputs(self) -> FloatArray:
        """y at the current state: y_j = d[first entry of j] for q_j >= 1, the top value for q_j = 0."""
        y = self.d[self.y_from_d] if self.d.size else np.zeros(len(self.zero_order))
        return np.where(self.zero_order, self.T, y)

    def _inputs(self, sp: SubsystemPlan, z: FloatArray, y: FloatArray) -> FloatArray:
        if sp.name in self.unlinked:
            return sp.offset + sp.Gz @ z
        return sp.offset + sp.Gz @ z + sp.Gy @ y

    def _culprits_of_singular_J(self, dTdz: FloatArray) -> str:
        """The subsystems in the constraints whose y^(q) do not depend on z (zero contribution to J)."""
        names = []
        for sp in self.queried:
            St = self.maps.St[:, sp.out_slice]
            if np.any(St != 0) and np.all(np.abs(St @ dTdz[sp.out_slice]) == 0):
                names.append(sp.name)
        return ", ".join(names)

    def largest_share_of_s(self) -> tuple[str, float]:
        """The subsystem whose terms contribute most to |s| (for a diverging run's message)."""
        best, size = "", -1.0
        for sp in self.plan.subsystems:
            share = self.maps.Sd[:, sp.d_slice] @ self.d[sp.d_slice] + self.maps.St[:, sp.out_slice] @ \
                self.T[sp.out_slice]
            value = float(np.max(np.abs(share))) if share.size else 0.0
            if value > size:
                best, size = sp.name, value
        return best, size

    # z-queries --------------------------------------------------------------------------------------
    def _stencil(self, sp: SubsystemPlan, z: FloatArray, y: FloatArray, jacobian: bool,
                 h: FloatArray) -> list[list[float]]:
        return stencil(sp, self._inputs(sp, z, y), h, jacobian)

    def absorb(self, sp: SubsystemPlan, top: list[list[float]], jac: list[list[list[float]]],
                jacobian: bool, h: FloatArray, dTdz: FloatArray | None, step: int) -> None:
        absorb(sp, top, jac, jacobian, h, self.T, dTdz, step)

    def query(self, z: FloatArray, jacobian: bool, y: FloatArray,
               only: list[SubsystemPlan] | None = None, rewindow: bool = False) -> FloatArray | None:
        """One round trip of z-queries to the queried subsystems (or ``only`` those) at the current state.

        With ``rewindow`` the subsystems that take windows are also asked for a new window around z.
        """
        h = fd_steps(z, self.fd)
        dTdz = np.zeros((len(self.T), len(z))) if jacobian else None
        targets = self.queried if only is None else only
        if not targets:
            return dTdz
        windowed = self.windowed_names if rewindow else set()
        w = self.win.halfwidths(z) if windowed else None
        requests = {sp.name: pack(TopRequest, run_id=self.co.run_id, state=self.state,
                                  points=self._stencil(sp, z, y, jacobian, h), jacobian=jacobian and sp.analytic,
                                  window=self.win.spec(sp, self._inputs(sp, z, y), cast(FloatArray, w))
                                  if sp.name in windowed and len(sp.fd_columns) else None)
                    for sp in targets}
        replies = self.exchange("top", requests, self.state)
        for sp in targets:
            rep: TopReply = replies[sp.name]
            self.absorb(sp, rep.top, rep.jacobian, jacobian, h, dTdz, self.state)
            if sp.name in windowed and len(sp.fd_columns):
                assert w is not None
                self.win.take(sp, rep.window, z, w, self.state, fixed_y=y)  # y is known by now
        return dTdz

    def on_surface(self, within: float | None = None) -> bool:
        """|s| is within ``within`` (1e-6 run.tol) at the state: z is on the sliding surface."""
        return bool(np.all(np.abs(self.s) <= (1e-6 * self.tol if within is None else within)))

    # the interface -----------------------------------------------------------------------------------
    def start(self, z: FloatArray) -> list[float]:
        """Row of t = 0: s and g at (x_0, z_0)."""
        self.z = z
        self.query(z, False, self.outputs())
        self.s = self.maps.s(self.d, self.T, z)
        self.g = self.maps.g(self.d, self.T, z)
        self.y = self.outputs()
        return [0.0, *z.tolist(), *self.s.tolist(), *self.g.tolist(), *self.y.tolist(), math.nan]

    def begin(self, k: int, t: float | None = None, h: float | None = None, attempt: int = 0,
              repeatable: bool = False, end: float | None = None) -> None:
        """Point A of step k: its first pass's step requests from the accepted state, sent at once (the
        subsystems work on it while the driver writes the last row down). The step is dt long, but for a last
        step that lands on a t_end that is not a multiple of dt; under error control the driver gives its
        start ``t``, its length ``h`` (and the time ``end`` it lands on), and the ``attempt`` of a step taken again
        (every subsystem keeping its state before it, ``repeatable``)."""
        assert self.coupling is not None
        self.k = k
        if t is None or h is None:
            self.t, self.h, self.t_next = k * self.dt, self.run.step_length(k), self.run.step_end(k)
        else:  # ``end``: the time it lands on exactly (an output time), else t + h
            end = t + h if end is None else end
            self.t, self.h = t, h
            self.t_next = self.run.t_end if abs(end - self.run.t_end) <= 1e-12 * self.run.t_end else end
        ps = self.coupling.begin(k, self.z, self.y, self.h / self.dt, attempt=attempt, repeatable=repeatable)
        self.sent = self.send(k, self.z, self.y, ps)

    #: what :meth:`state` keeps of the stepper between two steps (for a coordinator that resumes)
    STATE = ("z", "y", "s", "g", "d", "T", "state", "last_saturated", "history", "k", "t", "h", "t_next")

    def state_between_steps(self) -> dict[str, Any]:
        """The state between two steps, the coupling form's and the windows' included: what a resumed run
        continues from (:meth:`load_state_between_steps`)."""
        assert self.coupling is not None
        state = {name: getattr(self, name) for name in self.STATE}
        # the monitor's records as one array (pickling 200 dataclass instances at every step cost 0.4 ms)
        state["history"] = np.array([(r.s, r.saturated, r.remnant, r.jacobian) for r in self.history],
                                    dtype=float).reshape(-1, 4)
        return {"stepper": state, "coupling": self.coupling.state_between_steps(),
                "windows": self.win.state_between_steps()}

    def load_state_between_steps(self, saved: dict[str, Any]) -> None:
        assert self.coupling is not None
        for name in self.STATE:
            setattr(self, name, saved["stepper"][name])
        self.history = [StepRecord(*row) for row in np.asarray(saved["stepper"]["history"]).tolist()]
        self.coupling.load_state_between_steps(saved["coupling"])
        self.win.load_state_between_steps(saved["windows"])

    def snapshot(self) -> tuple[Any, ...]:
        """The accepted state, for :meth:`restore` (with the coupling form's history): a step taken back."""
        assert self.coupling is not None
        return (self.z, self.y, self.s, self.g, self.d.copy(), self.T.copy(), self.state, dict(self.replies),
                self.last_res, self.moved, self.last_saturated, list(self.history), self.coupling.save())

    def restore(self, saved: tuple[Any, ...]) -> None:
        """The state :meth:`snapshot` kept: the steps since are taken back (the subsystems are told so by
        the next step's attempt, which they redo from their checkpoints)."""
        assert self.coupling is not None
        (self.z, self.y, self.s, self.g, d, T, self.state, self.replies, self.last_res, self.moved,
         self.last_saturated, history, coupling) = saved
        self.d[:], self.T[:] = d, T
        self.history = list(history)
        self.coupling.load(coupling)

    def step(self, k: int) -> StepResult:
        """Every pass of step k (begun by :meth:`begin`): collect its replies and run the fast loop, then, as
        long as the coupling form asks for another pass, send it from the same accepted state."""
        sent, coupling = self.sent, self.coupling
        assert sent is not None and coupling is not None
        y_k = self.y
        passes = 0
        first = None
        while True:
            self.attempt = sent.ps.attempt
            z_new, remnant = self.complete(k, self.z, sent)
            passes += 1
            again = coupling.again(k, sent.ps, z_new, self.y, self.last_saturated)
            if again is None:
                return StepResult(z_new, remnant, passes, first if passes > 1 else None)
            if first is None and sent.ps.span == 1.0:  # (a start-up pass steps over a part of the step)
                first = np.concatenate([z_new, self.y])
            sent = self.sent = self.send(k, self.z, y_k, again)

    def accept(self, k: int, result: StepResult) -> list[float]:
        """Step k becomes the state, as its last pass left it; its results row.

        Raises
        ------
        DivergenceError
            When |s| grew at each of the last ``diverge_window`` steps by ``diverge_growth`` overall.
        """
        assert self.sent is not None and self.coupling is not None
        self.attempt = 0
        self._monitor(k)
        self.coupling.accept(k, self.sent.ps, result.z, self.y)
        self.z = result.z
        return [self.t_next, *self.z.tolist(), *self.s.tolist(), *self.g.tolist(), *self.y.tolist(),
                result.remnant]

    def send(self, k: int, z: FloatArray, y: FloatArray, ps: Pass = HELD) -> Sent:
        """Point A of step k: send every subsystem its step request from (z_k, y_k), and return at once.

        ``ps`` is the pass of the coupling form: the inputs' derivatives over the step (none: held), where the
        fast loop starts, and whether the step is repeatable or a repeat. Those whose inputs depend on z alone
        also evaluate y^(q) at the new state for the fast loop's start (and its stencil) in the same round
        trip, or fit a window around it.
        """
        windowed, early = self.windowed_names, self.early_names
        start = z if ps.start is None else ps.start
        h = fd_steps(start, self.fd) if early else start  # (placeholders: no stencil is asked for ...)
        w = self.win.halfwidths(start) if windowed else start  # (... or no window)
        if self.win.linked:  # windows over linked outputs: around their predicted values at the new state
            if ps.attempt:  # a repeated pass: around the last pass's outputs, as wide as the first pass's
                yc, wy = self.y.copy(), self.win.wy_first
            else:
                yc = self.win.y_pred = self.win.predicted_outputs(self.y, self.d, self.T)
                wy = self.win.wy_first = self.win.y_halfwidths(yc, self.y)
        else:
            yc = wy = y
        requests = {}
        t = self.t
        coupling = self.coupling
        for sp in self.plan.subsystems:
            if ps.resend is not None and sp.name not in ps.resend:
                continue
            u = self._inputs(sp, z, y)
            pts = self._stencil(sp, start, y, True, h) if sp.name in early else []
            du = coupling.input_derivatives(sp, ps.derivatives) if ps.derivatives is not None and sp.inputs \
                and coupling is not None else []
            requests[sp.name] = pack(StepRequest, run_id=self.co.run_id, step=k, t=t, dt=self.h * ps.span,
                                     inputs=u.tolist(), input_derivatives=du,
                                     repeatable=ps.repeatable and (bool(sp.inputs) or ps.sources), attempt=ps.attempt,
                                     points=pts, jacobian=bool(pts) and sp.analytic,
                                     window=self._step_window(sp, u, start, z, y, w, yc, wy)
                                     if sp.name in windowed else None)
        kept = {n: r for n, r in self.replies.items() if n not in requests} if ps.resend is not None else {}
        return Sent(requests, h, w, self.exchange.send("step", requests), yc, wy, ps, start, kept)

    def _step_window(self, sp: SubsystemPlan, u: FloatArray, start: FloatArray, z: FloatArray, y: FloatArray,
                     w: FloatArray, yc: FloatArray, wy: FloatArray) -> dict[str, Any]:
        """The window of a step request: around the fast loop's start (and the predicted linked outputs)."""
        if len(self.win.ycols[sp.name]):
            return self.win.spec(sp, self._inputs(sp, start, yc), w, wy)
        return self.win.spec(sp, u if start is z else self._inputs(sp, start, y), w)

    def complete(self, k: int, z: FloatArray, sent: Sent) -> tuple[FloatArray, float]:
        """Collect the replies of step k, then point B: n fast iterations from the pass's start (z_k when
        held). Returns z_{k+1} and the remnant."""
        plan = self.plan
        z = sent.start
        replies = self.exchange("step", sent.requests, k, sent=sent.handle)
        if sent.kept:
            replies = {**sent.kept, **replies}
        self.replies = replies
        self.state = k + 1
        for sp in plan.subsystems:
            rep: StepReply = replies[sp.name]
            rows = rep.derivatives
            if [len(r) for r in rows] != list(sp.orders):
                raise SubsystemError(f"subsystem {sp.name} returned derivatives of lengths "
                                     f"{[len(r) for r in rows]}, expected {list(sp.orders)}",
                                     subsystem=sp.name, step=k, code="bad_size")
            flat = [v for r in rows for v in r]
            if not all(map(math.isfinite, flat)):
                check_finite(np.asarray(flat, dtype=float), sp, "outputs and their derivatives", k)
            self.d[sp.d_slice] = flat
        # B: s and J at (x_{k+1}, z_k), then n fast iterations, as the run's z-query form gets y^(q)
        return self.form.point_b(k, z, sent, replies)

    def fast_loop(self, k: int, run: Callable[[], Any], dTdz: Callable[[], FloatArray]) -> Any:
        """Run the fast loop of step k, turning its numerical failures into errors that name the step and,
        where one can be named, the subsystem (``dTdz`` gives the last dT/dz, for a singular J)."""
        try:
            return run()
        except SingularJacobianError as exc:
            who = self._culprits_of_singular_J(dTdz())
            raise SingularJacobianError(
                f"{exc}" + (f": y^(q) of subsystem {who} no longer depends on the boundary variables it is "
                            "fed, so no z can satisfy the constraint" if who else ""),
                step=k, subsystem=who or None) from exc
        except DivergenceError as exc:
            if exc.subsystem is not None:
                exc.step = k
                raise
            who, share = self.largest_share_of_s()
            raise DivergenceError(f"{exc}; the largest share of s comes from subsystem {who} ({share:.3g})",
                                  step=k, subsystem=who) from exc
        except NumericalError as exc:
            exc.step = k
            raise

    def finish(self, k: int, z: FloatArray, res: Any) -> tuple[FloatArray, float]:
        """After the fast loop of a pass: the new s, g and y."""
        self.s = res.s
        self.g = self.maps.g(self.d, self.T, res.z)
        self.y = self.outputs()
        moved = np.abs(res.z - z)
        self.moved = moved if self.moved is None else np.maximum(self.moved, moved)
        self.last_res = res
        self.last_saturated = res.ended_saturated
        return res.z, res.remnant

    def _monitor(self, k: int) -> None:
        """Step k is kept as its last pass left it: the window widths learn how far z moved, and the
        divergence monitor looks at the step."""
        res = self.last_res
        assert res is not None and self.moved is not None
        self.win.learn(self.moved, self.y)
        self.moved = None
        self.history.append(StepRecord(s=float(np.abs(res.s).max()), saturated=res.saturated / self.n,
                                       remnant=res.remnant, jacobian=res.jacobian))
        del self.history[:-200]
        if growing(self.history, self.diverge_window, self.diverge_growth, self.tol):
            first, last = self.history[-self.diverge_window - 1].s, self.history[-1].s
            raise DivergenceError(f"|s| grew at each of the last {self.diverge_window} steps, from {first:.3g} to "
                                  f"{last:.3g}", step=k)

"""The Boundary Condition Coordinator loop: Table 1 of the paper over any transport (no math of its own).

The loop only builds requests, reads replies and calls the numerics kernel. It never sees a state or a
model: what it knows of each subsystem is its description, its outputs and their derivatives, and y^(q)
at the trial inputs it asks for.
"""

from __future__ import annotations

import logging
import math
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from ..config import SystemConfig
from ..errors import (
    ConfigError,
    CosimError,
    DivergenceError,
    NonFiniteOutputError,
    NumericalError,
    ProtocolError,
    SingularJacobianError,
    SubsystemError,
)
from ..numerics import fd_steps
from ..numerics.control import StepRecord, causes, drifting, growing
from ..protocol import (
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    decode,
    encode,
    pack,
)
from ..protocol.messages import PROTOCOL_VERSION
from ..transport.base import Transport
from .coupling import HELD, Coupling, Pass, coupling_problems, make_coupling, sources_that_cannot_repeat
from .diagnostics import DriftRow, convergence_advice, drift_advice, stability_note
from .exchange import Exchange, FaultPolicy
from .junctions import expand_junctions
from .plan import Plan, SubsystemPlan, compile_plan
from .results import ResultsWriter, RunSummary, write_summary
from .zforms import make_form
from .zquery import Windows, absorb, box_problems, check_finite, stencil

__all__ = ["Coordinator", "FaultPolicy", "Monitor", "new_run_id"]

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)
#: Called after every completed step with (steps done, steps planned).
Progress = Callable[[int, int], None]


class Monitor(Protocol):
    """Receives the run's status changes and every results row (e.g. to publish them on the bus)."""

    def status(self, info: Mapping[str, Any]) -> None: ...

    def row(self, values: Sequence[float], force: bool = False) -> None: ...


def new_run_id() -> str:
    """A fresh run id (12 hex digits)."""
    return uuid.uuid4().hex[:12]


class Coordinator:
    """Runs one system over one transport.

    Parameters
    ----------
    config
        The validated system.
    transport
        Reaches the subsystems named in ``config``.
    run_id
        Scopes every message; a fresh one by default.
    transport_name
        Recorded in the summary.
    """

    def __init__(self, config: SystemConfig, transport: Transport, run_id: str | None = None,
                 transport_name: str = "memory", faults: FaultPolicy | None = None,
                 report: Callable[[str], None] | None = None, restart: Callable[[str], None] | None = None
                 ) -> None:
        self.config = config
        self.run_id = run_id or new_run_id()
        self.transport_name = transport_name
        self.report = report or (lambda line: None)
        #: Every message to the subsystems goes through it (``restart``: starts a lost one's process again).
        self.exchange = Exchange(transport, self.run_id, faults, self.report, restart)
        self.exchange.parameters = {s.name: s.parameters for s in config.subsystems}
        self.plan: Plan | None = None
        self.descriptions: dict[str, DescribeReply] = self.exchange.descriptions
        self.coupling: Coupling | None = None
        self.summary: RunSummary | None = None  # once the run has ended: what summary.json holds

    def _units(self) -> dict[str, str]:
        """The unit of each results column that has one: boundary variables from the system file, outputs from
        the subsystems' descriptions."""
        units = {f"z.{b.name}": b.unit for b in self.config.boundaries if b.unit}
        for name, desc in self.descriptions.items():
            units.update({f"{name}.{o.name}": o.unit for o in desc.outputs if o.unit})
        return units

    def _unstable(self, lead: str = ". ") -> str:
        """For a run with an extrapolated coupling that diverged: why (lambda against dt, the defect's growth)."""
        c = self.coupling
        if c is None or c.name != "extrapolate":
            return ""
        growth = c.defect_growth(self.config.coordinator.diverge_window)
        return lead + stability_note(self.config.coordinator, self.config.run.dt, growth)

    def _diagnosis(self, loop: _Loop | None) -> str:
        """What to change, by the paper's convergence condition (Eq. 50), from the run's recent steps."""
        co = self.config.coordinator
        return self._unstable(lead="") or convergence_advice(causes(loop.history) if loop is not None else None,
                                                             co.n, co.eps0, co.lam)

    def _drift(self, stats: _Stats) -> str:
        """For a completed run whose s converged while |g| did not: the within-step drift of g on rows of
        index 2 or more, and what reduces it ("" if that is not what the run shows)."""
        run, co, plan = self.config.run, self.config.coordinator, self.plan
        if plan is None or not drifting(stats.late_s, stats.late_g, run.tol):
            return ""
        expansion = expand_junctions(self.config, self.descriptions)
        origin = expansion.origin()
        outputs = {c.name: c.outputs for c in expansion.config.constraints}
        sources = [n for n, d in self.descriptions.items() if not d.inputs]
        late = stats.late_rows if stats.late_rows is not None else np.full(len(plan.constraints), stats.late_g)
        rows = []
        for name, r, g in zip(plan.constraints, plan.index, late.tolist()):
            if g < run.tol:
                continue
            integral = None
            compiled = origin[name][0] if name in origin else None
            row = next((x for x in compiled.rows if x.name == name), None) if compiled is not None else None
            # a junction's equality row that compares efforts or flows, not yet their integrals
            if compiled is not None and row is not None and row.meaning.startswith(("equal efforts", "equal flows")):
                integral = (compiled.junction, "momentum" if compiled.kind == "common-effort" else "displacement",
                            compiled.providers)
            held = tuple(n for n in sources if any(ref.partition(".")[0] == n for ref in outputs.get(name, {})))
            rows.append(DriftRow(name, int(r), float(g), held, integral))
        return drift_advice(rows, stats.late_s, run.tol, co.lam, run.dt, co.coupling, co.coupling_order, sources)

    @property
    def transport(self) -> Transport:
        """The transport the run's messages go over."""
        return self.exchange.transport

    @transport.setter
    def transport(self, transport: Transport) -> None:
        self.exchange.transport = transport

    # -- handshake -----------------------------------------------------------------------------------
    def handshake(self) -> Plan:
        """Describe every subsystem with its parameters; check versions, ports and orders.

        Raises
        ------
        ConfigError
            Naming each subsystem whose reply does not fit the system file, before any step runs.
        """
        requests = {s.name: DescribeRequest(run_id=self.run_id, subsystem=s.name, parameters=s.parameters)
                    for s in self.config.subsystems}
        raw = self.exchange.raw("describe", {n: encode(m) for n, m in requests.items()})
        problems = []
        for name in requests:
            try:
                msg = decode(raw[name])
            except ProtocolError as exc:
                problems.append(f"subsystem.{name}: its describe reply is unreadable: {exc}")
                continue
            if isinstance(msg, ErrorReply):
                field = "parameters" if msg.code == "bad_parameters" else "source"
                problems.append(f"subsystem.{name}.{field}: {msg.message}")
            elif not isinstance(msg, DescribeReply):
                problems.append(f"subsystem.{name}: answered describe with a {msg.kind!r} message")
            elif msg.protocol != PROTOCOL_VERSION:
                problems.append(f"subsystem.{name}: speaks protocol {msg.protocol}, the coordinator "
                                f"{PROTOCOL_VERSION}; run both with the same cosim-bus version")
            elif msg.run_id != self.run_id or msg.subsystem != name:
                problems.append(f"subsystem.{name}: answered as {msg.subsystem!r} for run {msg.run_id!r}")
            else:
                self.descriptions[name] = msg
        if problems:
            raise ConfigError(problems)
        self.plan = compile_plan(self.config, self.descriptions)
        problems = coupling_problems(self.config.coordinator, self.plan, self.descriptions)
        problems += box_problems(self.plan, self.config.coordinator, self.descriptions)
        if problems:
            raise ConfigError(problems)
        # subsystems that one process serves: their step and top requests in one query, if the bus can
        self.exchange.use_batches({n: d.batch for n, d in self.descriptions.items()
                                   if d.batch in self.descriptions})
        return self.plan

    # -- the loop ------------------------------------------------------------------------------------
    def run(self, out_dir: Path, progress: Progress | None = None, monitor: Monitor | None = None
            ) -> RunSummary:
        """Run the whole time grid, writing ``results.csv`` row by row and ``summary.json`` at the end.

        Numerical and subsystem failures end the run with status ``diverged`` or ``failed``; they are
        reported in the summary, not raised. ``ConfigError`` from the handshake is raised.
        """
        t_start = time.perf_counter()
        plan = self.plan or self.handshake()
        out_dir.mkdir(parents=True, exist_ok=True)
        writer = ResultsWriter(out_dir / "results.csv", plan.columns())
        stats = _Stats(self.config.run.t_end / 2.0)
        cfg = self.config.run
        N = cfg.steps
        status, message, failed_step, culprit = "completed", "", None, None
        stopped: KeyboardInterrupt | None = None
        k = 0
        z = plan.z0.copy()
        t_loop = time.perf_counter()
        if monitor is not None:
            monitor.status({"run_id": self.run_id, "status": "running", "step": 0, "steps_planned": N})
        loop: _Loop | None = None
        coupling = make_coupling(self.config.coordinator, plan, cfg.dt,
                                 sources_repeat=not sources_that_cannot_repeat(plan, self.descriptions))
        self.coupling = coupling
        attempt = 0
        try:
            loop = _Loop(self, plan)
            row = loop.initial(z)
            writer.write(row)
            if monitor is not None:
                monitor.row(row)
            stats.add(0.0, loop.s, loop.g)
            sent = loop.send(0, z, loop.y, coupling.begin(0, z, loop.y)) if N else None
            for step in range(N):
                assert sent is not None  # sent above when N > 0
                y_k = loop.y
                while True:  # the passes of the step: one, unless the coupling form repeats it
                    attempt = sent.ps.attempt
                    z_new, remnant = loop.complete(step, z, sent)
                    again = coupling.again(step, sent.ps, z_new, loop.y, loop.last_saturated)
                    if again is None:
                        break
                    sent = loop.send(step, z, y_k, again)
                attempt = 0
                loop.accept(step)
                coupling.accept(step, sent.ps, z_new, loop.y)
                z = z_new
                row = [(step + 1) * cfg.dt, *z.tolist(), *loop.s.tolist(), *loop.g.tolist(), *loop.y.tolist(),
                       remnant]
                try:
                    if step + 1 < N:
                        k = step + 1
                        # the subsystems work on the next step ...
                        sent = loop.send(k, z, loop.y, coupling.begin(k, z, loop.y))
                finally:  # ... while this one is written down (and it is, even if the sending failed)
                    writer.write(row)
                    stats.add(row[0], loop.s, loop.g)
                    if monitor is not None:
                        monitor.row(row)
                    if progress is not None:
                        progress(step + 1, N)
            k = N
            message = f"completed {N} steps"
            rode = self.exchange.interruptions
            if rode:
                message += (f"; rode out {len(rode)} interruption(s) ("
                            + ", ".join(f"{'router' if i['cause'] == 'router' else i['cause']} lost at step "
                                        f"{i['step']} for {i['seconds']:.2f} s" for i in rode) + ")")
        except NonFiniteOutputError as exc:
            status, failed_step, culprit = "diverged", k, exc.subsystem
            message = f"diverged at step {k}{_at_pass(attempt)} (t = {k * cfg.dt:.6g} s): {exc}{self._unstable()}"
        except DivergenceError as exc:
            status, failed_step, culprit = "diverged", k, exc.subsystem
            message = (f"diverged at step {k}{_at_pass(attempt)} (t = {k * cfg.dt:.6g} s): {exc}. "
                       f"{self._unstable(lead='') or self._diagnosis(loop)}")
        except NumericalError as exc:
            status, failed_step, culprit = "failed", k, exc.subsystem
            message = f"failed at step {k}{_at_pass(attempt)} (t = {k * cfg.dt:.6g} s): {exc}"
        except SubsystemError as exc:
            status, failed_step, culprit = "failed", k, exc.subsystem
            message = f"failed at step {k}{_at_pass(attempt)} (t = {k * cfg.dt:.6g} s): {exc}"
        except CosimError as exc:
            status, failed_step = "failed", k
            message = f"failed at step {k}{_at_pass(attempt)} (t = {k * cfg.dt:.6g} s): {exc}"
        except KeyboardInterrupt as exc:  # Ctrl-C, or a signal that stops the run (its name in exc)
            status, failed_step, stopped = "failed", k, exc
        finally:
            writer.close()
        loop_s = time.perf_counter() - t_loop
        done = writer.rows - 1 if writer.rows else 0
        if stopped is not None:  # at the first step not kept (the signal may land while a row is written)
            failed_step = done
            message = (f"{stopped or 'interrupted'} at step {done} (t = {done * cfg.dt:.6g} s); results up to there "
                       "are kept")
        converged = (status == "completed" and stats.late_g < cfg.tol and stats.late_s < cfg.tol)
        queries = self.exchange.queries
        round_trips = self.exchange.round_trips
        diagnosis = ""
        if not converged and status != "failed":  # s converged while g drifts, or what Eq. 50 asks to change
            diagnosis = (self._drift(stats) if status == "completed" else "") or self._diagnosis(loop)
        summary = RunSummary(
            status=status, message=message, run_id=self.run_id, transport=self.transport_name,
            steps=done, steps_planned=N, dt=cfg.dt, t_end=cfg.t_end, t_reached=done * cfg.dt,
            max_abs_g=stats.max_g, max_abs_s=stats.max_s, late_max_abs_g=stats.late_g,
            late_max_abs_s=stats.late_s, converged=converged, tol=cfg.tol,
            final_z=dict(zip(plan.boundary, (float(v) for v in z))),
            index=dict(zip(plan.constraints, (int(r) for r in plan.index))),
            wall_s=time.perf_counter() - t_start, loop_s=loop_s,
            steps_per_s=done / loop_s if loop_s > 0 else math.nan,
            round_trips=round_trips, round_trips_per_step=round_trips / max(done, 1),
            window_fallbacks=loop.win.fallbacks if loop is not None else 0,
            coupling=coupling.name, coupling_order=coupling.order,
            coupling_passes_per_step=coupling.passes / max(done, 1) if done else math.nan,
            coupling_unconverged_steps=coupling.unconverged, coupling_max_defect=coupling.max_defect,
            coupling_startup_passes=coupling.startup_passes,
            queries=queries, queries_per_step=queries / max(done, 1),
            batches=self.exchange.batches,
            interruptions=list(self.exchange.interruptions), diagnosis=diagnosis,
            failed_step=failed_step, subsystem=culprit,
            units=self._units(),
            config=self.config.model_dump(mode="json", by_alias=True),
        )
        write_summary(out_dir / "summary.json", summary)
        self.summary = summary
        if monitor is not None:
            monitor.status({"run_id": self.run_id, "status": status, "step": done, "steps_planned": N,
                            "message": message, "late_max_abs_g": _finite_or_none(stats.late_g),
                            "final_z": summary.final_z})
        return summary


def _at_pass(attempt: int) -> str:
    """", pass 3" for the fourth pass of an iterated step (passes counted from 0: the first is no repeat)."""
    return f", pass {attempt + 1}" if attempt else ""


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None





class _Stats:
    """Running maxima of |g| and |s|, overall and on the second half."""

    def __init__(self, t_late: float) -> None:
        self.t_late = t_late
        self.max_g = self.max_s = 0.0
        self.late_g = self.late_s = math.nan
        self.late_rows: FloatArray | None = None  # late max |g| of each constraint

    def add(self, t: float, s: FloatArray, g: FloatArray) -> None:
        sg, ss = float(np.abs(g).max()), float(np.abs(s).max())
        self.max_g, self.max_s = max(self.max_g, sg), max(self.max_s, ss)
        if t >= self.t_late - 1e-12:
            self.late_g = sg if math.isnan(self.late_g) else max(self.late_g, sg)
            self.late_s = ss if math.isnan(self.late_s) else max(self.late_s, ss)
            rows = np.abs(np.asarray(g, dtype=float))
            self.late_rows = rows if self.late_rows is None else np.fmax(self.late_rows, rows)


@dataclass(slots=True)
class _Sent:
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




class _Loop:
    """The per-step state of one run: the latest derivatives, top values and outputs."""

    def __init__(self, co: Coordinator, plan: Plan) -> None:
        self.co = co
        self.exchange = co.exchange
        self.plan = plan
        self.maps = plan.maps
        settings = co.config.coordinator
        self.n, self.eps0, self.s_limit, self.fd = settings.n, settings.eps0, settings.s_limit, settings.fd_step
        self.dt = co.config.run.dt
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

    # values -----------------------------------------------------------------------------------------
    def _outputs(self) -> FloatArray:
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

    def _largest_share_of_s(self) -> tuple[str, float]:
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

    def _absorb(self, sp: SubsystemPlan, top: list[list[float]], jac: list[list[list[float]]],
                jacobian: bool, h: FloatArray, dTdz: FloatArray | None, step: int) -> None:
        absorb(sp, top, jac, jacobian, h, self.T, dTdz, step)

    def _query(self, z: FloatArray, jacobian: bool, y: FloatArray,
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
            self._absorb(sp, rep.top, rep.jacobian, jacobian, h, dTdz, self.state)
            if sp.name in windowed and len(sp.fd_columns):
                assert w is not None
                self.win.take(sp, rep.window, z, w, self.state, fixed_y=y)  # y is known by now
        return dTdz

    # phases -----------------------------------------------------------------------------------------
    def initial(self, z: FloatArray) -> list[float]:
        """Row of t = 0: s and g at (x_0, z_0)."""
        self._query(z, False, self._outputs())
        self.s = self.maps.s(self.d, self.T, z)
        self.g = self.maps.g(self.d, self.T, z)
        self.y = self._outputs()
        return [0.0, *z.tolist(), *self.s.tolist(), *self.g.tolist(), *self.y.tolist(), math.nan]

    def send(self, k: int, z: FloatArray, y: FloatArray, ps: Pass = HELD) -> _Sent:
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
        t = k * self.dt
        coupling = self.co.coupling
        for sp in self.plan.subsystems:
            if ps.resend is not None and sp.name not in ps.resend:
                continue
            u = self._inputs(sp, z, y)
            pts = self._stencil(sp, start, y, True, h) if sp.name in early else []
            du = coupling.input_derivatives(sp, ps.derivatives) if ps.derivatives is not None and sp.inputs \
                and coupling is not None else []
            requests[sp.name] = pack(StepRequest, run_id=self.co.run_id, step=k, t=t, dt=self.dt * ps.span,
                                     inputs=u.tolist(), input_derivatives=du,
                                     repeatable=ps.repeatable and (bool(sp.inputs) or ps.sources), attempt=ps.attempt,
                                     points=pts, jacobian=bool(pts) and sp.analytic,
                                     window=self._step_window(sp, u, start, z, y, w, yc, wy)
                                     if sp.name in windowed else None)
        kept = {n: r for n, r in self.replies.items() if n not in requests} if ps.resend is not None else {}
        return _Sent(requests, h, w, self.exchange.send("step", requests), yc, wy, ps, start, kept)

    def _step_window(self, sp: SubsystemPlan, u: FloatArray, start: FloatArray, z: FloatArray, y: FloatArray,
                     w: FloatArray, yc: FloatArray, wy: FloatArray) -> dict[str, Any]:
        """The window of a step request: around the fast loop's start (and the predicted linked outputs)."""
        if len(self.win.ycols[sp.name]):
            return self.win.spec(sp, self._inputs(sp, start, yc), w, wy)
        return self.win.spec(sp, u if start is z else self._inputs(sp, start, y), w)

    def complete(self, k: int, z: FloatArray, sent: _Sent) -> tuple[FloatArray, float]:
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

    def _fast_loop(self, k: int, run: Callable[[], Any], dTdz: Callable[[], FloatArray]) -> Any:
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
            who, share = self._largest_share_of_s()
            raise DivergenceError(f"{exc}; the largest share of s comes from subsystem {who} ({share:.3g})",
                                  step=k, subsystem=who) from exc
        except NumericalError as exc:
            exc.step = k
            raise

    def _finish(self, k: int, z: FloatArray, res: Any) -> tuple[FloatArray, float]:
        """After the fast loop of a pass: the new s, g and y."""
        self.s = res.s
        self.g = self.maps.g(self.d, self.T, res.z)
        self.y = self._outputs()
        moved = np.abs(res.z - z)
        self.moved = moved if self.moved is None else np.maximum(self.moved, moved)
        self.last_res = res
        self.last_saturated = res.ended_saturated
        return res.z, res.remnant

    def accept(self, k: int) -> None:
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

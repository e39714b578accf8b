"""The Boundary Condition Coordinator loop: Table 1 of the paper over any transport (no math of its own).

The loop only builds requests, reads replies and calls the numerics kernel. It never sees a state or a
model: what it knows of each subsystem is its description, its outputs and their derivatives, and y^(q)
at the trial inputs it asks for.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import Settings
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
from ..numerics.control import causes, drifting, solve_initial
from ..numerics.stepsize import PIController, doubling_error
from ..protocol import (
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    decode,
    encode,
)
from ..protocol.messages import MAX_ATTEMPTS, PROTOCOL_VERSION
from ..transport.base import Transport
from .coupling import Coupling, coupling_problems, make_coupling, sources_that_cannot_repeat
from .diagnostics import DriftRow, convergence_advice, drift_advice, stability_note
from .exchange import Exchange, FaultPolicy
from .junctions import column_units
from .plan import Plan, compile_plan
from .results import ResultsWriter, RunSummary, write_summary
from .stepper import Stepper
from .zquery import box_problems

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

    def __init__(self, config: Settings, transport: Transport, run_id: str | None = None,
                 transport_name: str = "memory", faults: FaultPolicy | None = None,
                 report: Callable[[str], None] | None = None, restart: Callable[[str], None] | None = None
                 ) -> None:
        self.config = config
        self.run_id = run_id or new_run_id()
        self.transport_name = transport_name
        self.report = report or (lambda line: None)
        #: Every message to the subsystems goes through it (``restart``: starts a lost one's process again).
        self.exchange = Exchange(transport, self.run_id, faults, self.report, restart)
        self.exchange.parameters = {s.name: dict(s.parameters) for s in config.subsystems}
        self.plan: Plan | None = None
        self.descriptions: dict[str, DescribeReply] = self.exchange.descriptions
        self.coupling: Coupling | None = None
        self.summary: RunSummary | None = None  # once the run has ended: what summary.json holds

    def _units(self) -> dict[str, str]:
        """The unit of each results column that has one (``junctions.column_units``): boundary variables from the
        system file or their junction's ports, outputs from the subsystems' descriptions, g and s from both."""
        assert self.plan is not None
        return column_units(self.plan.expansion, self.descriptions)

    def _unstable(self, lead: str = ". ") -> str:
        """For a run with an extrapolated coupling that diverged: why (lambda against dt, the defect's growth)."""
        c = self.coupling
        if c is None or c.name != "extrapolate":
            return ""
        growth = c.defect_growth(self.config.coordinator.diverge_window)
        return lead + stability_note(self.config.coordinator, self.config.run.dt, growth)

    def _diagnosis(self, loop: Stepper | None) -> str:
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
        expansion = plan.expansion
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
        requests = {s.name: DescribeRequest(run_id=self.run_id, subsystem=s.name, parameters=dict(s.parameters))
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
        if self.config.run.adaptive:
            problems += [f"subsystem.{n}: run.rtol / run.atol check each step by redoing it as two half steps from "
                         f"the subsystems' checkpoints, but {n} cannot save and restore its state (its class "
                         "implements no save_state / restore_state); give a fixed step (no rtol / atol)"
                         for n, d in self.descriptions.items() if not d.capabilities.repeat]
        problems += box_problems(self.plan, self.config.coordinator, self.descriptions)
        if problems:
            raise ConfigError(problems)
        # subsystems that one process serves: their step and top requests in one query, if the bus can
        self.exchange.use_batches({n: d.batch for n, d in self.descriptions.items()
                                   if d.batch in self.descriptions})
        if self.plan.consistent.any():
            self.plan = dataclasses.replace(self.plan, z0=self._consistent_z0(self.plan))
        return self.plan

    def _adaptive(self, loop: Stepper, emit: Callable[[list[float]], None], progress: Progress | None) -> int:
        """Error control: each step of h is taken, then taken again as two half steps from the subsystems'
        checkpoints; the half steps are kept when the difference (the estimate of their local error) is within
        the tolerance per unit step, else the step is redone shorter. A PI controller sets the next h.
        Returns the steps kept (the half steps, each a row of results.csv).

        Raises
        ------
        NumericalError
            When a step of dt_min cannot meet the tolerance: naming the time, the estimate and the value that
            dominates it.
        """
        run, plan = self.config.run, loop.plan
        names = [f"z.{b}" for b in plan.boundary] + list(plan.outputs)
        order = 1 if self.config.coordinator.coupling == "hold" else self.config.coordinator.coupling_order + 1
        control = PIController(order)
        t, k, attempt = 0.0, 0, 0
        h = min(run.dt, run.dt_max, run.t_end)
        on = 1e-6 * run.tol  # s this close to 0 at a step's ends: z is on the sliding surface there

        def on_surface() -> bool:
            return bool(np.all(np.abs(loop.s) <= on))

        def sliding() -> bool:  # at the end of the pass just taken
            return not loop.last_saturated and on_surface()

        while run.t_end - t > 1e-12 * run.t_end:
            h = min(h, run.dt_max)
            left = run.t_end - t
            if left <= h * (1 + 1e-9):
                h = left  # land on t_end
            elif left < 1.5 * h:
                h = left / 2  # two steps to t_end rather than a sliver at the end
            before = loop.snapshot()
            values_before = np.concatenate([loop.z, loop.y])
            off = not on_surface()
            if attempt + 2 * self.config.coordinator.coupling_max_passes >= MAX_ATTEMPTS:
                raise NumericalError(f"the step from t = {t:.6g} s was redone shorter {self.control.rejected} times "
                                     f"in all and its error estimate still exceeds the tolerance (now h = {h:.3g} "
                                     "s); loosen rtol / atol or raise run.dt_min", step=k)
            loop.begin(k, t, h, attempt=attempt, repeatable=True)  # the whole step
            whole = loop.step(k)
            full = np.concatenate([whole.z, loop.y])
            reaching = off or not sliding()
            loop.restore(before)
            # its first half, redone (after the whole step's passes: iterate takes several)
            loop.begin(k, t, h / 2, attempt=loop.attempt + 1, repeatable=True)
            halved = loop.step(k)
            used = loop.attempt  # the last attempt at step k
            first = loop.accept(k, halved)
            loop.begin(k + 1, t + h / 2, h / 2, repeatable=True)  # its second half
            second_step = loop.step(k + 1)
            half = np.concatenate([second_step.z, loop.y])
            if reaching or not sliding():
                # the reaching phase (s not 0 at one of the step's ends, the fast loop cut to eps0): z jumps or
                # moves by n Newton steps a macro step, however long the step, so its values are not an error of
                # the step; the outputs' are
                nz = len(plan.boundary)
                full[:nz], half[:nz] = values_before[:nz], values_before[:nz]
            est = doubling_error(full, half, values_before, run.atol, run.rtol, h, order)
            if est.norm <= 1.0 or h <= run.dt_min * (1 + 1e-9):
                if est.norm > 1.0:
                    loop.restore(before)
                    loop.t = t
                    worst = names[est.worst] if 0 <= est.worst < len(names) else "?"
                    who = (f"boundary variable {worst[2:]}" if worst.startswith("z.") else
                           f"output {worst} of subsystem {worst.split('.')[0]}")
                    raise NumericalError(
                        f"the error estimate {est.delta[est.worst]:.3g} of {who} over a step of {h:.3g} s "
                        f"(run.dt_min) is {est.norm:.3g} times what atol = {run.atol:g}, rtol = {run.rtol:g} allow "
                        "there: the tolerance cannot be met; loosen rtol / atol or lower run.dt_min", step=k,
                        subsystem=None if worst.startswith("z.") else worst.split(".")[0])
                second = loop.accept(k + 1, second_step)
                emit(first)
                emit(second)
                self.control.kept(h, est.delta)
                k, t, attempt = k + 2, second[0], 0
                h = control.accepted(h, est.norm)
                if progress is not None:
                    progress(int(1000 * t / run.t_end), 1000)
            else:
                loop.restore(before)  # the subsystems are two steps on: the next attempt redoes step k
                self.control.rejected += 1
                attempt = used + 1
                h = max(control.rejected(h, est.norm), run.dt_min)
        return k

    def _consistent_z0(self, plan: Plan) -> FloatArray:
        """z0 with s(x_0, z0) = 0 in the boundary variables declared ``initial = "consistent"``, by z-queries at
        the initial state (no subsystem is stepped).

        Raises
        ------
        ConfigError
            Naming those boundary variables, when Newton's method does not settle or s does not depend on them.
        """
        stepper = Stepper(self, plan)
        maps = plan.maps

        def oracle(z: FloatArray, jacobian: bool) -> tuple[FloatArray, FloatArray | None]:
            dTdz = stepper.query(z, True, stepper.outputs())
            return maps.s(stepper.d, stepper.T, z), maps.jacobian(
                dTdz if dTdz is not None else np.zeros((len(stepper.T), len(z))))

        names = [b for b, c in zip(plan.boundary, plan.consistent) if c]
        keys = ", ".join(f"boundary.{b}.initial" for b in names)
        try:
            got = solve_initial(plan.z0, plan.consistent, oracle)
        except SingularJacobianError as exc:
            raise ConfigError(f"{keys} = \"consistent\": {exc}; give {'it' if len(names) == 1 else 'them'} a "
                              "number") from None
        if not got.converged or not np.all(np.isfinite(got.z)):
            raise ConfigError(f"{keys} = \"consistent\": Newton's method on s(x_0, z_0) = 0 did not settle in "
                              f"{got.iterations} steps (last z0 = {got.z.tolist()}, |s| = "
                              f"{float(np.max(np.abs(got.s))):.3g}); give {'it' if len(names) == 1 else 'them'} a "
                              "number close to the consistent value")
        z0: FloatArray = got.z
        return z0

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
        loop: Stepper | None = None
        coupling = make_coupling(self.config.coordinator, plan, cfg.dt,
                                 sources_repeat=not sources_that_cannot_repeat(plan, self.descriptions),
                                 startup=not cfg.adaptive)
        self.coupling = coupling

        def now() -> int:  # the step in progress
            return loop.k if loop is not None else 0

        def at(k: int) -> str:  # where a failure happened: the step, its pass, the time
            t = loop.t if loop is not None else k * cfg.dt
            return f"{k}{_at_pass(loop.attempt if loop is not None else 0)} (t = {t:.6g} s)"

        def emit(row: list[float]) -> None:
            assert loop is not None
            writer.write(row)
            stats.add(row[0], loop.s, loop.g)
            if monitor is not None:
                monitor.row(row)

        self.control = _Control()
        try:
            loop = Stepper(self, plan, coupling)
            emit(loop.start(z))
            if cfg.adaptive:
                N = 0
                k = self._adaptive(loop, emit, progress)
            else:
                if N:
                    loop.begin(0)
                for step in range(N):
                    row = loop.accept(step, loop.step(step))
                    try:
                        if step + 1 < N:
                            loop.begin(step + 1)  # the subsystems work on the next step ...
                    finally:  # ... while this one is written down (and it is, even if the sending failed)
                        emit(row)
                        if progress is not None:
                            progress(step + 1, N)
                k = N
            message = f"completed {k} steps" + (f" of {self.control.smallest():.3g} to "
                                                f"{self.control.largest():.3g} s under error control"
                                                if cfg.adaptive else "")
            rode = self.exchange.interruptions
            if rode:
                message += (f"; rode out {len(rode)} interruption(s) ("
                            + ", ".join(f"{'router' if i['cause'] == 'router' else i['cause']} lost at step "
                                        f"{i['step']} for {i['seconds']:.2f} s" for i in rode) + ")")
        except NonFiniteOutputError as exc:
            status, failed_step, culprit = "diverged", now(), exc.subsystem
            message = f"diverged at step {at(now())}: {exc}{self._unstable()}"
        except DivergenceError as exc:
            status, failed_step, culprit = "diverged", now(), exc.subsystem
            message = (f"diverged at step {at(now())}: {exc}. "
                       f"{self._unstable(lead='') or self._diagnosis(loop)}")
        except NumericalError as exc:
            status, failed_step, culprit = "failed", now(), exc.subsystem
            message = f"failed at step {at(now())}: {exc}"
        except SubsystemError as exc:
            status, failed_step, culprit = "failed", now(), exc.subsystem
            message = f"failed at step {at(now())}: {exc}"
        except CosimError as exc:
            status, failed_step = "failed", now()
            message = f"failed at step {at(now())}: {exc}"
        except KeyboardInterrupt as exc:  # Ctrl-C, or a signal that stops the run (its name in exc)
            status, failed_step, stopped = "failed", now(), exc
        finally:
            writer.close()
        loop_s = time.perf_counter() - t_loop
        if loop is not None:
            z = loop.z  # the last step kept
        done = writer.rows - 1 if writer.rows else 0
        reached = (writer.last_t if cfg.adaptive else cfg.step_end(done - 1)) if done else 0.0
        last = cfg.step_length(done - 1) if done and not cfg.adaptive else math.nan  # dt but maybe the last
        if stopped is not None:  # at the first step not kept (the signal may land while a row is written)
            failed_step = done
            message = (f"{stopped or 'interrupted'} at step {done} (t = {reached:.6g} s); results up to there "
                       "are kept")
        converged = (status == "completed" and stats.late_g < cfg.tol and stats.late_s < cfg.tol)
        queries = self.exchange.queries
        round_trips = self.exchange.round_trips
        diagnosis = ""
        if not converged and status != "failed":  # s converged while g drifts, or what Eq. 50 asks to change
            diagnosis = (self._drift(stats) if status == "completed" else "") or self._diagnosis(loop)
        summary = RunSummary(
            status=status, message=message, run_id=self.run_id, transport=self.transport_name,
            steps=done, steps_planned=N, dt=cfg.dt, t_end=cfg.t_end, t_reached=reached,
            max_abs_g=stats.max_g, max_abs_s=stats.max_s, late_max_abs_g=stats.late_g,
            late_max_abs_s=stats.late_s, converged=converged, tol=cfg.tol,
            final_z=dict(zip(plan.boundary, (float(v) for v in z))),
            index=dict(zip(plan.constraints, (int(r) for r in plan.index))),
            wall_s=time.perf_counter() - t_start, loop_s=loop_s,
            steps_per_s=done / loop_s if loop_s > 0 else math.nan,
            round_trips=round_trips, round_trips_per_step=round_trips / max(done, 1),
            steps_accepted=done, steps_rejected=self.control.rejected,
            dt_smallest=self.control.smallest() if cfg.adaptive else
            min(cfg.dt, last) if done > 1 else last,
            dt_largest=self.control.largest() if cfg.adaptive else max(cfg.dt, last) if done > 1 else last,
            dt_median=self.control.median() if cfg.adaptive else
            cfg.dt if done > 2 else (cfg.dt + last) / 2 if done == 2 else last,
            error_estimate_max=self.control.estimate_final(), error_estimate_final=self.control.estimate_final(),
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
            config=dict(self.config.dump),
        )
        write_summary(out_dir / "summary.json", summary)
        self.summary = summary
        if monitor is not None:
            monitor.status({"run_id": self.run_id, "status": status, "step": done, "steps_planned": N,
                            "message": message, "late_max_abs_g": _finite_or_none(stats.late_g),
                            "final_z": summary.final_z})
        return summary


class _Control:
    """What error control did: the steps kept (their lengths, their local estimates) and those redone."""

    def __init__(self) -> None:
        self.lengths: list[float] = []  # of the steps kept (each half of a checked step)
        self.rejected = 0
        self.accumulated: FloatArray | None = None  # the sum of the kept steps' local estimates, per value

    def kept(self, h: float, delta: FloatArray) -> None:
        self.lengths += [h / 2, h / 2]
        self.accumulated = delta.copy() if self.accumulated is None else self.accumulated + delta

    def smallest(self) -> float:
        return min(self.lengths) if self.lengths else math.nan

    def largest(self) -> float:
        return max(self.lengths) if self.lengths else math.nan

    def median(self) -> float:
        return float(np.median(self.lengths)) if self.lengths else math.nan

    def estimate_final(self) -> float:
        """The estimate of the global error at the end: the largest sum of the kept steps' local estimates (the
        sums only grow, so it is also the largest over the run: summary.json's error_estimate_max)."""
        return float(np.max(self.accumulated)) if self.accumulated is not None and self.accumulated.size \
            else math.nan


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

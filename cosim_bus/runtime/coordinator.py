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
    ResultsError,
    SingularJacobianError,
    SubsystemError,
)
from ..numerics.control import causes, drifting, solve_initial
from ..protocol import (
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    RestoreRequest,
    decode,
    encode,
)
from ..protocol.messages import PROTOCOL_VERSION
from ..transport.base import Transport
from .adaptive import ErrorControl, StepLog, defect_values, kind_of_estimate
from .coupling import Coupling, coupling_problems, make_coupling, sources_that_cannot_repeat
from .diagnostics import DriftRow, convergence_advice, drift_advice, stability_note
from .exchange import Exchange, FaultPolicy
from .junctions import column_units
from .plan import Plan, compile_plan
from .results import ResultsWriter, RunSummary, write_summary
from .resume import write_checkpoint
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
        self.estimator = "defect"  # how the steps' error is estimated (after the handshake)
        self.repeat = True  # every subsystem can redo a step from its checkpoint
        #: where the state after every step kept is written, for a run that resumes (None: nowhere)
        self.checkpoint: Path | None = None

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

    def _checkpoint(self, between: dict[str, Any], steps: int, rows: int, stats: _Stats, log: StepLog,
                    kept: _Kept) -> None:
        """The coordinator's state after ``steps`` steps, for a run that resumes (:mod:`.resume`)."""
        assert self.checkpoint is not None
        write_checkpoint(self.checkpoint, {
            "run_id": self.run_id, "system": dict(self.config.dump), "steps": steps, "rows": rows, **between,
            "stats": dict(vars(stats)), "log": dict(vars(log)), "kept": (kept.steps, kept.t),
            "round_trips": self.exchange.round_trips, "interruptions": list(self.exchange.interruptions)})

    def _resumed(self, saved: Mapping[str, Any], loop: Stepper, stats: _Stats, log: StepLog, kept: _Kept) -> int:
        """Take the state of a checkpoint (:meth:`_checkpoint`); the step to go on from."""
        loop.load_state_between_steps(dict(saved))
        vars(stats).update(saved["stats"])
        vars(log).update(saved["log"])
        kept.steps, kept.t = saved["kept"]
        self.exchange.round_trips = saved["round_trips"]
        self.exchange.interruptions[:0] = saved["interruptions"]
        return int(saved["steps"])

    def columns(self) -> list[str]:
        """The header of results.csv (after the handshake): the plan's, and ``dt`` where the step varies."""
        assert self.plan is not None
        return self.plan.columns() + (["dt"] if self.config.run.adaptive else [])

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
        run = self.config.run
        cannot = [n for n, d in self.descriptions.items() if not d.capabilities.repeat]
        self.repeat = not cannot
        if run.adaptive:
            self.estimator = run.estimator or ("doubling" if not cannot else "defect")
            if self.estimator == "doubling":
                problems += [f"subsystem.{n}: run.estimator = \"doubling\" checks each step by redoing it as two "
                             f"half steps from the subsystems' checkpoints, but {n} cannot save and restore its "
                             "state (its class implements no save_state / restore_state); use estimator = "
                             "\"defect\" (no step redone: the estimate predicts the next step only) or a fixed "
                             "step" for n in cannot]
        else:
            self.estimator = "defect"
        problems += box_problems(self.plan, self.config.coordinator, self.descriptions)
        if problems:
            raise ConfigError(problems)
        # subsystems that one process serves: their step and top requests in one query, if the bus can
        self.exchange.use_batches({n: d.batch for n, d in self.descriptions.items()
                                   if d.batch in self.descriptions})
        if self.plan.consistent.any():
            self.plan = dataclasses.replace(self.plan, z0=self._consistent_z0(self.plan))
        return self.plan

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
    def restore(self, state: int) -> None:
        """Every subsystem back to ``state`` (steps completed) from its own checkpoint, for a resumed run.

        Raises
        ------
        ConfigError
            Naming each subsystem that cannot restore that state.
        """
        raw = self.exchange.raw("restore", {n: encode(RestoreRequest(run_id=self.run_id, state=state))
                                            for n in self.descriptions})
        problems = []
        for name, data in raw.items():
            try:
                msg = decode(data)
            except ProtocolError as exc:
                problems.append(f"subsystem.{name}: its restore reply is unreadable: {exc}")
                continue
            if isinstance(msg, ErrorReply):
                problems.append(f"subsystem.{name}: cannot restore the state after step {state}: {msg.message}")
        if problems:
            raise ConfigError(problems)

    def run(self, out_dir: Path, progress: Progress | None = None, monitor: Monitor | None = None,
            resume: Mapping[str, Any] | None = None) -> RunSummary:
        """Run the whole time grid, writing ``results.csv`` row by row and ``summary.json`` at the end.

        With ``resume`` (a coordinator's checkpoint, :mod:`.resume`; the subsystems restored to its step by
        :meth:`restore`) the run goes on from there, its earlier rows kept. With :attr:`checkpoint` set, the
        state after every step kept is written there.

        Numerical and subsystem failures end the run with status ``diverged`` or ``failed``; they are
        reported in the summary, not raised. ``ConfigError`` from the handshake is raised.
        """
        t_start = time.perf_counter()
        plan = self.plan or self.handshake()
        out_dir.mkdir(parents=True, exist_ok=True)
        writer = ResultsWriter(out_dir / "results.csv", self.columns(),
                               keep=resume["rows"] if resume is not None else None)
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
        log = StepLog(kind_of_estimate(self.estimator, coupling.name))
        kept = _Kept()

        def now() -> int:  # the step in progress
            return loop.k if loop is not None else 0

        def at(k: int) -> str:  # where a failure happened: the step, its pass, the time
            t = loop.t if loop is not None else k * cfg.dt
            return f"{k}{_at_pass(loop.attempt if loop is not None else 0)} (t = {t:.6g} s)"

        def emit(row: list[float], written: bool = True) -> None:
            assert loop is not None
            if cfg.adaptive:
                row = [*row, row[0] - kept.t if row[0] else math.nan]  # the dt column
            if written:
                writer.write(row)
                if monitor is not None:
                    monitor.row(row)
            stats.add(row[0], loop.s, loop.g)
            if row[0] > 0:
                kept.steps += 1
            kept.t = row[0]

        first = 0  # the first step this run takes (a resumed run: the step its checkpoint was taken after)
        try:
            loop = Stepper(self, plan, coupling)
            if resume is None:
                emit(loop.start(z))
            else:
                first = self._resumed(resume, loop, stats, log, kept)
            if cfg.adaptive:
                N = 0
                k = ErrorControl(self, loop, emit, log, self.estimator, self.repeat, progress).drive()
            else:
                if first < N:
                    loop.begin(first)
                every = cfg.every
                for step in range(first, N):
                    off = not loop.on_surface(cfg.tol)  # (the reaching phase: as error control does)
                    degree = coupling.degree()
                    result = loop.step(step)
                    predicted, found, factor = defect_values(loop, result, degree)
                    if off or loop.last_saturated:
                        predicted[: len(plan.boundary)] = found[: len(plan.boundary)]
                    row = loop.accept(step, result)
                    between = loop.state_between_steps() if self.checkpoint is not None else None
                    try:
                        if step + 1 < N:
                            loop.begin(step + 1)  # the subsystems work on the next step ...
                    finally:  # ... while this one is written down (and it is, even if the sending failed)
                        emit(row, (step + 1) % every == 0 or step + 1 == N)
                        log.kept(_information(predicted, found, factor))
                        if between is not None:
                            self._checkpoint(between, step + 1, writer.rows, stats, log, kept)
                        if progress is not None:
                            progress(step + 1, N)
                k = N
            message = f"completed {k} steps" + (f" of {log.smallest():.3g} to {log.largest():.3g} s under error "
                                                "control" if cfg.adaptive else "")
            if first:
                message += f" (resumed after step {first}, from the coordinator's checkpoint)"
            if log.rejected:
                message += f" ({log.rejected} redone shorter)"
            if log.over:
                message += (f"; {log.over} step(s) exceeded the tolerance and were kept (prediction only: "
                            f"{', '.join(n for n, d in self.descriptions.items() if not d.capabilities.repeat)} "
                            "cannot redo a step)")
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
        if cfg.output_interval or cfg.adaptive:
            done, reached = kept.steps, kept.t
        else:  # a row per step: the file is what was kept (a signal may land between a write and its count)
            done = writer.rows - 1 if writer.rows else 0
            reached = cfg.step_end(done - 1) if done else 0.0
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
            steps_accepted=done, steps_rejected=log.rejected, steps_over_tolerance=log.over,
            rejections=list(log.rejections),
            dt_smallest=log.smallest() if cfg.adaptive else min(cfg.dt, last) if done > 1 else last,
            dt_largest=log.largest() if cfg.adaptive else max(cfg.dt, last) if done > 1 else last,
            dt_median=log.median() if cfg.adaptive else
            cfg.dt if done > 2 else (cfg.dt + last) / 2 if done == 2 else last,
            estimator=self.estimator, error_estimate_of=log.of,
            error_estimate_max=log.estimate_max(), error_estimate_final=log.estimate_final(),
            output_interval=cfg.output_interval or None,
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
        try:
            write_summary(out_dir / "summary.json", summary)
        except ResultsError as exc:  # the rows are kept; the summary is what the caller is given
            summary = dataclasses.replace(summary, status="failed", message=f"{message}; {exc}", converged=False)
        self.summary = summary
        if monitor is not None:
            monitor.status({"run_id": self.run_id, "status": status, "step": done, "steps_planned": N,
                            "message": message, "late_max_abs_g": _finite_or_none(stats.late_g),
                            "final_z": summary.final_z})
        return summary


def _information(predicted: FloatArray, found: FloatArray, factor: float) -> FloatArray:
    """A fixed step's defect estimate, per value (what the tolerance would be compared with)."""
    delta = factor * np.abs(found - predicted)
    return np.where(np.isnan(delta), 0.0, delta)


def _at_pass(attempt: int) -> str:
    """", pass 3" for the fourth pass of an iterated step (passes counted from 0: the first is no repeat)."""
    return f", pass {attempt + 1}" if attempt else ""


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None





@dataclasses.dataclass
class _Kept:
    """The steps kept so far and the time the last one ended at."""

    steps: int = 0
    t: float = 0.0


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

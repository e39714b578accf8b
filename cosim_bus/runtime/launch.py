"""One run's lifecycle, the same for ``cosim run``, ``cosim coordinate`` and :func:`cosim_bus.simulate`.

::

    run_system(system, out, Where)  ->  (coordinator or None, RunSummary)

      clear out/ of an earlier run's plots and logs
      start the subsystems: in this process (memory), one ``cosim serve`` process each beside this
        process's own router (embedded), or find them on a bus (external)
      handshake; refuse junctions singular at the initial point
      run the time grid (results.csv row by row, summary.json at the end, written once by the coordinator)
      a stop signal outside the loop: the summary of what was kept

The callers parse and print: :class:`Hooks` tells them what happens, in order; nothing here prints.
A :class:`~cosim_bus.errors.ConfigError` (the system does not fit its subsystems) is raised before step 0,
naming the system file; every run-time failure is in the summary.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..config import SystemFile
from ..errors import ConfigError
from .coordinator import Coordinator, Progress
from .exchange import FaultPolicy
from .results import PLOT_FILES, STEP_PLOT, Claim, RunSummary, claim_folder, read_results, write_summary
from .signals import Stopped

__all__ = ["Where", "Hooks", "run_system", "clear_earlier_run", "claim_folder"]


def _quiet(line: str) -> None:
    pass


@dataclass(frozen=True)
class Where:
    """Where the subsystems run, and how long to wait for them.

    ``transport``: ``"memory"`` (in this process), ``"embedded"`` (a router of this process's own on a free
    loopback port and one ``cosim serve`` child per subsystem, or per source with ``group_by_source``), or
    ``"external"`` (services already on the bus ``bus``, on run ``run_id``; ``stop_services`` tells them to
    stop at the end).
    """

    transport: Literal["memory", "embedded", "external"] = "memory"
    wait: float = 30.0
    timeout: float = 2.0
    faults: FaultPolicy | None = None
    group_by_source: bool = False
    bus: Any = None  # BusOptions, for "external"
    run_id: str = ""
    stop_services: bool = False

    @property
    def transport_name(self) -> str:
        """As summary.json names it."""
        return "memory" if self.transport == "memory" else "zenoh"


@dataclass(frozen=True)
class Hooks:
    """What a caller is told, in the order it happens.

    ``report``: lines about the bus (the router, the services started, those found, restarts) and about the
    results folder (what an earlier run left there and was removed). ``started``: the run has started, with
    its run id where it is known then (memory: after the handshake). ``ready``: after the handshake and the
    checks at the initial point, before step 0 (a :class:`ConfigError` raised here refuses the run).
    ``progress``: after every step.
    """

    report: Callable[[str], None] = _quiet
    started: Callable[[str | None], None] = field(default=lambda run_id: None)
    ready: Callable[[Coordinator], None] = field(default=lambda co: None)
    progress: Progress | None = None


def run_system(system: SystemFile, out: Path, where: Where = Where(), hooks: Hooks = Hooks(),
               source: str | None = None, claim: Claim | None = None, argument: str = "out",
               resume: Mapping[str, Any] | None = None) -> tuple[Coordinator | None, RunSummary]:
    """Run ``system`` into the folder ``out``; the coordinator (None if it never started) and the summary.

    The folder has one writer at a time: ``claim`` (:func:`~.results.claim_folder`, held by the caller), or
    it is claimed here, before anything starts, and released at the end. Its summary.json says "running"
    from the handshake on (a run refused before leaves the folder as it was).

    Raises
    ------
    ConfigError
        The folder is another run's or cannot be written (naming ``argument``), the system does not fit its
        subsystems, or a junction is singular at the initial point; nothing ran. It names ``source`` (the
        system file) when it does not name a file of its own.

    With ``resume`` (the coordinator's checkpoint of the run in ``out``, :func:`~.resume.read_checkpoint`) the
    run goes on from that checkpoint: its services started again (embedded) or found on the bus, each restored
    to its step from its own checkpoint.
    """
    own = claim is None
    held = claim_folder(out, argument) if claim is None else claim
    try:
        return _run_claimed(system, held.path, where, hooks, source, resume)
    finally:
        if own:
            held.release()


def _run_claimed(system: SystemFile, out: Path, where: Where, hooks: Hooks, source: str | None,
                 resume: Mapping[str, Any] | None = None) -> tuple[Coordinator | None, RunSummary]:
    t0 = time.perf_counter()
    ready: list[Any] = []  # the coordinator, once it has handshaken, and the results.csv it found

    def on_ready(co: Coordinator) -> None:
        ready.extend((co, _mtime(out / "results.csv")))
        if system.settings.junctions:
            from .preflight import check_initial_jacobian

            check_initial_jacobian(co)
        hooks.ready(co)
        # from here on the folder is this run's: an earlier run's summary would say it is another's
        write_summary(out / "summary.json", _summary(
            system, where, "running", f"running since {time.strftime('%Y-%m-%d %H:%M:%S')} (pid {os.getpid()})",
            co.run_id))

    try:
        if where.transport == "memory":
            if resume is not None:
                raise ConfigError("--resume: a run over --transport memory keeps no checkpoints to go on from; "
                                  "resume a run over Zenoh")
            from .local import memory_coordinator

            co = memory_coordinator(system)
            co.handshake()
            hooks.started(co.run_id)
            _clear(out, hooks.report)
            on_ready(co)
            return co, co.run(out, hooks.progress)
        hooks.started(where.run_id or None)
        _clear(out, hooks.report)
        if where.transport == "embedded":
            from .distributed import run_embedded

            return run_embedded(system, out, wait=where.wait, timeout=where.timeout, faults=where.faults,
                                progress=hooks.progress, group_by_source=where.group_by_source,
                                report=hooks.report, on_ready=on_ready, resume=resume)
        from .distributed import coordinate

        return coordinate(system, where.bus, where.run_id, out, wait=where.wait, timeout=where.timeout,
                          faults=where.faults, progress=hooks.progress, report=hooks.report,
                          stop_services=where.stop_services, on_ready=on_ready, resume=resume)
    except ConfigError as exc:
        if source is None or exc.source is not None:
            raise
        raise ConfigError(exc.problems, source=source) from None
    except Stopped as exc:  # before the run's loop, or after its summary
        return (ready[0] if ready else None), _stopped_outside_the_loop(exc, ready, system, out, where, t0)


def clear_earlier_run(out: Path) -> list[str]:
    """Remove what an earlier run left in ``out`` that this one might not write again: its plots and its
    services' logs (``logs/*.log``). Only in a directory that holds a run (results.csv or summary.json) and
    only those files: results.csv and summary.json are rewritten by the new run, anything else stays.
    Returns the files removed, relative to ``out``."""
    if not ((out / "results.csv").is_file() or (out / "summary.json").is_file()):
        return []
    removed = []
    logs = out / "logs"
    plots = [out / name for name in (*PLOT_FILES, STEP_PLOT)]
    for path in plots + (sorted(logs.glob("*.log")) if logs.is_dir() else []):
        if path.is_file():
            path.unlink()
            removed.append(path.relative_to(out).as_posix())
    if logs.is_dir() and not any(logs.iterdir()):
        logs.rmdir()  # a run with services makes it again
    return removed


def _clear(out: Path, report: Callable[[str], None]) -> None:
    """Clear ``out`` of an earlier run's plots and logs, saying so."""
    removed = clear_earlier_run(out)
    logs = sum(name.startswith("logs/") for name in removed)
    items = [name for name in removed if not name.startswith("logs/")]
    items += [f"logs/ ({logs} file{'s' if logs != 1 else ''})"] if logs else []
    if items:
        report(f"  removed from {out}/ what an earlier run left there: {', '.join(items)}")


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def _stopped_outside_the_loop(exc: Any, ready: list[Any], system: SystemFile, out: Path, where: Where,
                              t0: float) -> RunSummary:
    """The summary of a run a signal stopped outside the coordinator's loop (``ready``: the coordinator and
    the results.csv found after the handshake, if it had handshaken): the coordinator's own if its run had
    ended, else a new one, with the steps the run's results.csv kept if it had begun one."""
    co: Coordinator | None = ready[0] if ready else None
    before = ready[1] if ready else None
    if co is not None and co.summary is not None:  # the run had ended (its summary.json is written)
        return co.summary
    cfg = system.settings
    csv = out / "results.csv"
    steps = 0
    if co is not None and _mtime(csv) not in (None, before):  # written since the handshake: this run's
        try:
            steps = max(len(read_results(csv)[1]) - 1, 0)
        except (OSError, ValueError):
            pass
    if steps:  # the loop had ended; the coordinator was closing the run
        message = f"{exc} at step {steps} (t = {cfg.run.step_end(steps - 1):.6g} s); results up to there are kept"
    else:
        when = "after the handshake" if co is not None else "before the handshake was done"
        message = f"{exc} before step 0 ({when}); nothing was computed"
    summary = _summary(system, where, "failed", message, co.run_id if co is not None else where.run_id, steps, t0)
    out.mkdir(parents=True, exist_ok=True)
    write_summary(out / "summary.json", summary)
    return summary


def _summary(system: SystemFile, where: Where, status: str, message: str, run_id: str = "", steps: int = 0,
             t0: float = 0.0) -> RunSummary:
    """A summary from the settings alone: of a run about to start ("running"), or stopped outside its loop."""
    cfg = system.settings
    return RunSummary(
        status=status, message=message, run_id=run_id or where.run_id, transport=where.transport_name, steps=steps,
        steps_planned=cfg.run.steps, dt=cfg.run.dt, t_end=cfg.run.t_end,
        t_reached=cfg.run.step_end(steps - 1) if steps else 0.0, max_abs_g=math.nan, max_abs_s=math.nan,
        late_max_abs_g=math.nan, late_max_abs_s=math.nan, converged=False, tol=cfg.run.tol, final_z={}, index={},
        wall_s=time.perf_counter() - t0 if t0 else 0.0, loop_s=0.0, steps_per_s=math.nan, round_trips=0,
        round_trips_per_step=0.0, failed_step=steps if status != "running" else None, config=dict(cfg.dump))

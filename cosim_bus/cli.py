"""The ``cosim`` command line.

Exit codes: 0 the run completed; 1 it diverged or failed (results so far are on disk); 2 the system
file or the arguments are wrong (nothing ran); 128 + the signal's number (143, 129) when SIGTERM or SIGHUP
stopped ``cosim run`` or ``cosim coordinate`` (the summary says so; the completed steps are kept).
``cosim serve``, ``cosim router`` and ``cosim watch`` stop cleanly on SIGTERM, SIGINT and SIGHUP (exit 0);
``cosim watch --timeout S`` exits 1 when S seconds pass without any status or row of the run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

# what every command needs; the rest is imported by the commands that use it, so that ``cosim --help`` and
# ``cosim serve`` load no more than their own work takes (a service: neither the system file's models nor plots)
from ._version import __version__
from .errors import ConfigError, CosimError, TransportError

if TYPE_CHECKING:
    from .runtime.service import QueryBudget
    from .security import TlsFiles

__all__ = ["main"]


def _fmt(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.3g}"


class _ProgressLine:
    """A one-line progress bar with steps/s on a terminal; silent otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.start: tuple[int, float] | None = None  # the first step seen, and when: start-up is not counted
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if self.start is None:
            self.start = (done, now)
        if not self.enabled or (now - self.last < 0.1 and done < total):
            return
        self.last = now
        first, t0 = self.start
        rate = (done - first) / (now - t0) if now > t0 else 0.0
        width = 30
        fill = int(width * done / max(total, 1))
        sys.stderr.write(f"\r  [{'#' * fill}{'.' * (width - fill)}] {done}/{total} steps  {rate:,.0f} steps/s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _bus(args: argparse.Namespace, mode: str | None = None) -> Any:
    from .transport.zenoh_bus import BusOptions

    return BusOptions(mode=args.mode or mode, connect=tuple(args.connect), listen=tuple(args.listen),
                      config_file=args.config, multicast=args.multicast_scouting,
                      extra=_tls(args).pairs(), retry=getattr(args, "router_wait", 0.0))


def _tls(args: argparse.Namespace) -> TlsFiles:
    from .security import TlsFiles

    return TlsFiles(getattr(args, "tls_ca", None), getattr(args, "tls_cert", None), getattr(args, "tls_key", None))


def _arg_problems(args: argparse.Namespace) -> list[str]:
    """Every problem with the command line at once: ids, endpoints, TLS files, numbers, budgets."""
    from .protocol import keys

    problems: list[str] = []
    for flag, attr, what in (("--run", "run", "run id"), ("--name", "name", "subsystem name")):
        value = getattr(args, attr, None)
        for one in [value] if isinstance(value, str) else (value if isinstance(value, list) else []):
            try:
                keys.check_segment(one, what)
            except ValueError as exc:
                problems.append(f"{flag if args.command != 'watch' else 'RUN'}: {exc}")
    for run in getattr(args, "acl_runs", None) or ():
        try:
            keys.check_segment(run, "run id")
        except ValueError as exc:
            problems.append(f"--run: {exc}")
    if hasattr(args, "connect"):  # a command on the bus
        from .security import check_endpoints

        tls = _tls(args)
        problems += tls.problems()
        problems += check_endpoints(args.connect, "--connect", tls, listening=False)
        problems += check_endpoints(args.listen, "--listen", tls, listening=True)
        if args.config and not Path(args.config).is_file():
            problems.append(f"--config: file {args.config} does not exist")
    for flag, attr, least in (("--wait", "wait", 0.0), ("--router-wait", "router_wait", 0.0),
                              ("--reconnect", "reconnect", 0.0), ("--resume-wait", "resume_wait", 0.0)):
        value = getattr(args, attr, None)
        if value is not None and not (math.isfinite(value) and value >= least):
            problems.append(f"{flag} {value:g}: must be a number of seconds >= 0")
    for flag, attr in (("--timeout", "timeout"),):
        value = getattr(args, attr, None)
        if value is not None and args.command != "watch" and not (math.isfinite(value) and value > 0):
            problems.append(f"{flag} {value:g}: must be a number of seconds > 0")
    if args.command == "serve":
        problems += _budget(args).problems()
    return problems


def _budget(args: argparse.Namespace) -> QueryBudget:
    from .runtime.service import QueryBudget

    return QueryBudget(max_queries_per_step=args.max_queries_per_step, max_window=args.max_window)


def _print_plan(co: Any) -> None:
    """What a run is about to do, from its coordinator after the handshake (its plan and settings)."""
    plan, cfg = co.plan, co.config
    for s in cfg.subsystems:
        d = co.descriptions[s.name]
        outs = ", ".join(f"{o.name} (q={o.order})" for o in d.outputs)
        print(f"  subsystem {s.name}: {s.source}; outputs {outs}")
    if cfg.junctions:
        for j in plan.expansion.compiled:
            who = f"; {', '.join(j.providers)} decide{'s' if len(j.providers) == 1 else ''} its common variable" \
                if j.providers else ""
            print(f"  junction {j.junction} ({j.kind}): {j.case}{who}")
    cons = ", ".join(f"{c} (index {r})" for c, r in zip(plan.constraints, plan.index))
    bounds = ", ".join(f"{b} (consistent z0 = {z:.10g})" if c else b
                       for b, z, c in zip(plan.boundary, plan.z0.tolist(), plan.consistent.tolist()))
    print(f"  boundary {bounds}; constraints {cons}")
    c = cfg.coordinator
    r = cfg.run
    how = {"doubling": "step doubling", "defect": "the defect estimate"}[co.estimator]
    rows = f", a row every {r.output_interval:g} s" if r.output_interval else ""
    grid = (f"error control to t = {r.t_end:g} s (rtol = {r.rtol:g}, atol = {r.atol:g}; {how}, steps of "
            f"{r.dt_min:.3g} to {r.dt_max:.3g} s, the first {r.dt:g} s{rows})" if r.adaptive else
            f"{r.steps} steps of dt = {r.dt:g} s to t = {r.t_end:g} s{rows}")
    print(f"  {grid}; "
          f"lambda = {c.lam:g}, n = {c.n}, eps0 = {c.eps0:g}, z-query {c.zquery}"
          + (f", coupling {c.coupling} (order {c.coupling_order})" if c.coupling != "hold" else ""))
    from .runtime.diagnostics import budget_notes, extrapolation_warning, startup_note

    for line in budget_notes(plan, c, co.descriptions):
        print(f"  {line}")
    note = startup_note(c, plan, co.descriptions)
    if note:
        print(f"  {note}")

    if r.adaptive and not co.repeat:
        cannot = ", ".join(n for n, d in co.descriptions.items() if not d.capabilities.repeat)
        print(f"  prediction only: {cannot} cannot redo a step (no checkpoints), so no step is taken back: the "
              f"first step is {max(r.dt * 1e-3, r.dt_min):.3g} s, the estimate of each step sets the next one, and "
              "a step over the tolerance is kept and counted")
    warning = extrapolation_warning(c, cfg.run.dt)
    if warning:
        print(f"  {warning}")


def _some(items: list[str], what: str = "") -> str:
    """A list for one line of output: all of it up to 6 items, else the first three and the last."""
    if len(items) <= 6:
        return ", ".join(items)
    return ", ".join(items[:3]) + f", ..., {items[-1]} ({len(items)}{' ' + what if what else ''})"


def _per_step(value: float | None, one: str, many: str) -> str:
    """A number per step and what it counts, singular when it prints as 1: "1 round trip", "1.06 round trips"."""
    text = _fmt(value)
    return f"{text} {one if text == '1' else many}"


def _finish(summary: Any, out: Path, plots_wanted: bool) -> int:
    from .numerics.control import drifting

    plots = []
    if plots_wanted:
        from .plotting import plot_run

        plots = plot_run(out)
    verdict = "converged" if summary.converged else "did not converge"
    if not summary.converged and drifting(summary.late_max_abs_s, summary.late_max_abs_g, summary.tol):
        verdict = "s converged, g drifts above tol"  # s = 0 at the step ends: see the diagnosis
    z = _some([f"{k} = {v:.6g}" for k, v in summary.final_z.items()], "boundary variables in summary.json")
    print(f"{summary.status}: {summary.message}" if summary.status != "completed" else
          f"completed: {summary.steps} steps in {summary.loop_s:.3g} s ({summary.steps_per_s:,.0f} steps/s), "
          f"{_per_step(summary.round_trips_per_step, 'round trip', 'round trips')} per step"
          + (f" ({_per_step(summary.queries_per_step, 'bus query', 'bus queries')}: the requests to "
             + "; ".join(_some(g) for g in summary.batches.values()) + " go in one query per process)"
             if summary.batches else ""))
    if summary.coupling != "hold":
        print("  " + _coupling_line(summary))
    adaptive = bool(summary.config.get("run", {}).get("rtol") or summary.config.get("run", {}).get("atol"))
    if adaptive:
        print(f"  error control: {summary.steps_accepted} steps of {_fmt(summary.dt_smallest)} to "
              f"{_fmt(summary.dt_largest)} s (median {_fmt(summary.dt_median)} s), {summary.steps_rejected} redone "
              f"shorter" + (f", {summary.steps_over_tolerance} kept over the tolerance (prediction only)"
                            if summary.steps_over_tolerance else "") + f"; {_estimate(summary)}")
    else:
        if summary.steps_accepted and summary.dt_smallest != summary.dt_largest:
            if summary.dt_largest == summary.dt and summary.t_reached == summary.t_end:  # the last step only
                print(f"  the last step is {summary.dt_smallest:.6g} s long: it lands on t_end = "
                      f"{summary.t_end:.6g} s, which is not a multiple of dt = {summary.dt:g} s")
            else:
                print(f"  steps of {_fmt(summary.dt_smallest)} to {_fmt(summary.dt_largest)} s (median "
                      f"{_fmt(summary.dt_median)} s)")
        if math.isfinite(summary.error_estimate_max):
            print(f"  {_estimate(summary)}; give run.rtol / run.atol to control it")
    if summary.status == "completed":
        print(f"  {verdict} (tol {summary.tol:g}): late max|g| = {_fmt(summary.late_max_abs_g)}, "
              f"late max|s| = {_fmt(summary.late_max_abs_s)}, max|s| = {_fmt(summary.max_abs_s)}; final {z}")
    else:  # the second half ("late") was not reached, or not in full: what the kept steps show
        planned = f" of {summary.steps_planned}" if summary.steps_planned else ""
        print(f"  kept {summary.steps}{planned} steps (to t = {summary.t_reached:.6g} s): "
              f"max|g| = {_fmt(summary.max_abs_g)}, max|s| = {_fmt(summary.max_abs_s)}; last {z}")
    if summary.diagnosis and summary.status == "completed":
        print(f"  {summary.diagnosis}")
    files = ["results.csv", "summary.json"] + [p.name for p in plots]
    print(f"  results in {out}/: {', '.join(files)}")
    return 0 if summary.status == "completed" else 1


def _estimate(summary: Any) -> str:
    """The error estimate of a run, in words: of what, how, how large."""
    if summary.error_estimate_of == "inputs":
        how = "held" if summary.coupling == "hold" else "extrapolated"
        return (f"estimated error: inputs off by up to {_fmt(summary.error_estimate_max)} from z {how} over each "
                "step (the coupling's defect, in the boundary variables' units; not the subsystems' own error)")
    how = "step doubling" if summary.estimator == "doubling" else "the iterated coupling's defect"
    return (f"estimated error of the outputs and boundary variables {_fmt(summary.error_estimate_final)} at most "
            f"({how}, in their units)")


def _coupling_line(summary: Any) -> str:
    """How the coupling form did: passes per step, and what did not settle."""
    line = (f"coupling {summary.coupling} (order {summary.coupling_order}): "
            f"{_per_step(summary.coupling_passes_per_step, 'pass', 'passes')} per step "
            "(subsystem steps per macro step, repeats counted); "
            f"largest connection defect {_fmt(summary.coupling_max_defect)}")
    if summary.coupling_startup_passes:
        line += f"; {summary.coupling_startup_passes} of them start-up passes over parts of the first step"
    if summary.coupling_unconverged_steps:
        line += (f"; {summary.coupling_unconverged_steps} step(s) kept unsettled after coordinator."
                 "coupling_max_passes passes")
    return line


def cmd_run(args: argparse.Namespace) -> int:
    from .runtime.exchange import FaultPolicy
    from .runtime.launch import Where

    where = Where("memory" if args.transport == "memory" else "embedded", wait=args.wait, timeout=args.timeout,
                  faults=FaultPolicy(reconnect=args.reconnect, resume=args.resume_wait),
                  group_by_source=args.group_by_source)
    header = (lambda run_id: f"cosim run {args.system}  (transport: memory, run {run_id})") \
        if where.transport == "memory" else (lambda run_id: f"cosim run {args.system}  (transport: zenoh, one "
                                                             "process per subsystem)")
    return _run(args, where, header)


def cmd_coordinate(args: argparse.Namespace) -> int:
    from .runtime.exchange import FaultPolicy
    from .runtime.launch import Where

    where = Where("external", wait=args.wait, timeout=args.timeout, bus=_bus(args), run_id=args.run,
                  faults=FaultPolicy(reconnect=args.reconnect, resume=args.resume_wait),
                  stop_services=args.stop_services)
    return _run(args, where, lambda run_id: f"cosim coordinate {args.system}  (run {run_id!r})")


def _checkpoint_to_resume(system: Any, out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The coordinator's checkpoint of the run in ``out``, checked against the system given now."""
    from .errors import ConfigError
    from .runtime.resume import read_checkpoint

    saved = read_checkpoint(out)
    now = dict(system.settings.dump)
    if saved["system"] != now:
        keys = sorted(_differences(saved["system"], now))
        raise ConfigError(f"--resume: the system differs from the run in {out}/ ({', '.join(keys[:5])}); give the "
                          "SYSTEM and --set of that run")
    run = getattr(args, "run", None)
    if run is not None and run != saved["run_id"]:
        raise ConfigError(f"--resume: the run in {out}/ is run {saved['run_id']!r}, not {run!r}; give --run "
                          f"{saved['run_id']}")
    return saved


def _differences(a: Any, b: Any, at: str = "") -> list[str]:
    """The keys (TABLE.KEY, entries by name) where two system dumps differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in _differences(a.get(k), b.get(k), f"{at}.{k}" if at else str(k))]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b))
                for d in _differences(x, y, f"{at}.{x.get('name', i) if isinstance(x, dict) else i}")]
    return [] if a == b else [at or "the system"]


def _run(args: argparse.Namespace, where: Any, header: Any) -> int:
    """``cosim run`` and ``cosim coordinate``: the run's lifecycle (:func:`~cosim_bus.runtime.launch.run_system`)
    with what it tells printed, a stop signal turned into the exit code 128 + its number."""
    from .config import load_system
    from .runtime.launch import Hooks, claim_folder, run_system
    from .runtime.signals import StopSignals

    system = load_system(args.system, args.set)
    chosen = Path(args.out) if args.out else Path("runs") / Path(args.system).stem
    say = (lambda line: None) if args.quiet else print
    resume = _checkpoint_to_resume(system, chosen, args) if args.resume else None
    # one writer per folder: a given --out another run holds is refused; the default folder moves aside
    claim = claim_folder(chosen, "--out", elsewhere=not args.out and resume is None)
    out = claim.path
    if out != chosen:
        print(f"{chosen}/ is being written by another run: this run writes to {out}/")
    if resume is not None:
        say(f"resuming the run in {out}/ after step {resume['steps']} (run {resume['run_id']})")
    hooks = Hooks(report=say, started=lambda run_id: say(header(run_id)),
                  ready=lambda co: None if args.quiet else _print_plan(co),
                  progress=_ProgressLine(sys.stderr.isatty() and not args.quiet))
    tracebacks = _SupplierTracebacks(args.verbose)
    with claim, StopSignals() as signals, tracebacks:
        _, summary = run_system(system, out, where, hooks, source=args.system, claim=claim, resume=resume)
        summary = signals.note(summary, out)
    if signals.received:
        return _stopped(summary, out, signals.exit_code)
    code = _finish(summary, out, not args.no_plots)
    for line in tracebacks.after(summary, out):
        print(line)
    return code


class _SupplierTracebacks:
    """The tracebacks of what a supplier's code raised. In this process (memory), each is printed to stderr
    with ``--verbose`` and held back otherwise (the failure names the file and line); over zenoh, a service
    logs it to ``logs/NAME.log``. :meth:`after` says where to find it."""

    def __init__(self, verbose: bool) -> None:
        import logging

        self.verbose = verbose
        self.held = 0
        self._logger = logging.getLogger("cosim_bus.runtime.service")
        me = self

        class Handler(logging.Handler):
            def emit(self, record: logging.LogRecord) -> None:
                if record.exc_info and not me.verbose:
                    me.held += 1
                    return
                print(logging.Formatter("%(message)s").format(record), file=sys.stderr)

        self._handler = Handler()

    def __enter__(self) -> _SupplierTracebacks:
        self._logger.addHandler(self._handler)
        self._logger.propagate = False
        return self

    def __exit__(self, *exc: object) -> None:
        self._logger.removeHandler(self._handler)
        self._logger.propagate = True

    def after(self, summary: Any, out: Path) -> list[str]:
        """Lines to print after the outcome of a run that failed on an exception of a subsystem."""
        if summary.status == "completed" or not summary.subsystem or " raised " not in summary.message:
            return []
        if self.held:
            return ["  the whole traceback: the same command with --verbose"]
        log = out / "logs" / f"{summary.subsystem}.log"
        try:
            text = log.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return []
        start = text.rfind("Traceback (most recent call last):")
        if start < 0:
            return []
        if not self.verbose:
            return [f"  the whole traceback: {log}"]
        lines = text[start:].splitlines()
        # the frames are indented; the exception's own line ends it
        end = next((i for i, line in enumerate(lines[1:], 1) if line and not line[0].isspace()), len(lines) - 1)
        return [f"  the traceback, from {log}:", *("    " + line for line in lines[:end + 1])]


def _stopped(summary: Any, out: Path, code: int) -> int:
    """What a run stopped by a signal prints (no plots: it was asked to stop; ``cosim plot`` draws them)."""
    if summary.final_z:  # the coordinator's summary
        _finish(summary, out, False)
    else:
        print(f"{summary.status}: {summary.message}\n  summary in {out}/summary.json")
    return code


def cmd_serve(args: argparse.Namespace) -> int:
    from .runtime.distributed import serve

    return serve(args.target, args.name, args.run, _bus(args), publish=not args.no_publish,
                 state_dir=Path(args.state_dir) if args.state_dir else None, budget=_budget(args),
                 report=lambda line: print(line, flush=True), parent_pid=args.parent_pid)


def cmd_router(args: argparse.Namespace) -> int:
    import threading

    from .runtime.signals import on_stop_signals
    from .transport.zenoh_bus import open_session

    if not args.listen and not args.config:
        args.listen = [f"{'tls' if _tls(args).enabled else 'tcp'}/127.0.0.1:7447"]
    bus = _bus(args, mode="router")
    stop = threading.Event()
    on_stop_signals(lambda *_: stop.set())
    with open_session(bus):
        print(f"cosim router: listening ({bus.describe()}); Ctrl-C to stop", flush=True)
        while not stop.wait(0.5):
            pass
    print("cosim router: stopped", flush=True)
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    import threading

    from .runtime.distributed import Reachability
    from .runtime.signals import on_stop_signals
    from .transport.zenoh_bus import AliveEverywhere, open_session, watch_run

    stop = threading.Event()
    on_stop_signals(lambda *_: stop.set())
    columns: list[str] = []
    seen: dict[str, bool] = {}  # "run": its status or rows came; "ended": a final status came

    def on_status(info: dict[str, Any]) -> None:
        if not isinstance(info, dict):
            return  # not a status message: dropped
        line = f"[{info.get('status')}] step {info.get('step')}/{info.get('steps_planned')}"
        seen["run"] = True
        seen["ended"] = info.get("status") in ("completed", "diverged", "failed")
        if info.get("message"):
            line += f": {info['message']}"
        print(line, flush=True)
        if seen["ended"] and not args.follow:
            stop.set()

    def on_rows(batch: dict[str, Any]) -> None:
        rows = batch.get("rows") if isinstance(batch, dict) else None
        if not isinstance(rows, list) or not all(isinstance(r, list) and all(
                v is None or isinstance(v, int | float) for v in r) for r in rows):
            return  # not a batch of rows: dropped
        seen["run"] = True
        if not columns:
            columns.extend(str(c) for c in batch.get("columns", []) if isinstance(batch.get("columns"), list))
            if args.rows:
                print("  ".join(columns), flush=True)
        if args.rows:
            for r in rows:
                print("  ".join("n/a" if v is None else f"{v:.6g}" for v in r), flush=True)

    bus = _bus(args)
    code = 0
    with open_session(bus, lambda line: print(f"cosim watch: {line}", flush=True)) as session:
        subs = watch_run(session, args.run, on_status, on_rows)
        alive = AliveEverywhere(session)  # what the bus has, if the run never shows: seen during the watch
        print(f"cosim watch: run {args.run!r}; waiting for status ...", flush=True)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        reach = Reachability(session, bus.connect, "cosim watch", lambda line: print(line, flush=True))
        while not stop.wait(0.2):
            if deadline is not None and time.monotonic() > deadline:
                if seen.get("run"):  # it saw the run: watched as long as asked
                    print(f"cosim watch: timeout after {args.timeout:g} s"
                          + ("" if seen.get("ended") else "; the run had not ended"), flush=True)
                else:
                    print(_unseen(session, args.run, args.timeout, reach, alive.seen()), file=sys.stderr,
                          flush=True)
                    code = 1
                break
            reach.check()
        for s in subs:
            s.undeclare()
        alive.close()
    return code


def _unseen(session: Any, run: str, timeout: float, reach: Any, during: set[tuple[str, str]]) -> str:
    """Why ``cosim watch`` saw nothing of run ``run`` within ``timeout`` seconds: nothing was reachable, the
    runs the bus does have (``during``: the subsystems seen alive during the watch, and a survey now; the
    closest run as a guess), or no coordinator running it."""
    import difflib

    from .runtime.distributed import router_command, runs_seen
    from .transport.zenoh_bus import alive_subsystems, linked

    text = f"cosim watch: timeout after {timeout:g} s without any status of run {run!r}"
    where = ", ".join(reach.endpoints)
    if reach.endpoints and not reach.reached and not linked(session):
        return (f"{text}: nothing was reachable at {where}; is a router running there "
                f"({router_command(reach.endpoints[0])})?")
    by_run: dict[str, set[str]] = {}
    for r, name in during | alive_subsystems(session, timeout=1.0, runs=[run]):
        by_run.setdefault(r, set()).add(name)
    here = sorted(by_run.pop(run, set()))
    text += f": no coordinator published one (is `cosim coordinate ... --run {run}` running?)"
    if here:
        text += f"; run {run!r} has subsystems {_some(here)}, waiting for their coordinator"
    if by_run:
        runs = runs_seen(by_run)
        text += "; on the bus: " + "; ".join(f"run {r!r} has {_some(sorted(by_run[r]))}" for r in runs[:5])
        guess = difflib.get_close_matches(run, runs, n=1)
        if guess:
            text += f"; did you mean cosim watch {guess[0]}?"
    return text


def cmd_fmu(args: argparse.Namespace) -> int:
    from .fmi import inspect_fmu, needs_fmpy

    path = Path(args.fmu)
    if not path.is_file():
        raise ConfigError(f"{path} does not exist")
    missing = needs_fmpy()
    if missing:
        raise ConfigError(missing)
    report, problems = inspect_fmu(path, args.name)
    if report:
        print(report)
    for problem in problems:
        print(f"cosim-bus would refuse {path.name}: {problem}", file=sys.stderr)
    return 1 if problems else 0


def cmd_describe(args: argparse.Namespace) -> int:
    import json

    from .config import load_system
    from .runtime.local import memory_coordinator
    from .runtime.preflight import describe_system, render

    system = load_system(args.system, args.set)
    try:
        info, problem = describe_system(memory_coordinator(system))
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(f"cosim describe {args.system}  (in-memory handshake; nothing is stepped)")
            print("\n".join(render(info)))
        if problem is not None:
            raise problem
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=args.system) from None
    return 0


def cmd_acl(args: argparse.Namespace) -> int:
    from .config import load_system
    from .security import Identities, access_control, render_json5

    system = load_system(args.system)
    names = [s.name for s in system.config.subsystems]
    suppliers, problems = {}, []
    for item in args.supplier:
        name, sep, ident = item.partition("=")
        if not sep or not ident:
            problems.append(f"--supplier {item!r}: expected NAME=ID, e.g. --supplier A=supplier-a.example")
        elif name not in names:
            problems.append(f"--supplier {item!r}: the system has no subsystem {name!r} (have: {', '.join(names)})")
        else:
            suppliers[name] = ident
    ids = Identities(coordinator=args.coordinator, suppliers=suppliers, watchers=tuple(args.watcher), by=args.by)
    if not problems:
        try:
            section = access_control(args.acl_runs, names, ids)
        except ValueError as exc:
            problems.append(str(exc))
    if problems:
        raise ConfigError(problems)
    who = ", ".join(f"{n} = {ids.supplier(n)}" for n in names)
    watchers = f"; watchers = {', '.join(args.watcher)}" if args.watcher else ""
    text = render_json5(section, f"{_acl_command(args)}\n"
                                 f"access control for the router (by {args.by}): coordinator = {args.coordinator}; "
                                 f"{who}\nuse: cosim router --config THIS_FILE --listen tls/HOST:PORT "
                                 "--tls-ca CA --tls-cert CERT --tls-key KEY")
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"cosim acl: wrote {args.out} (runs {', '.join(args.acl_runs)}; coordinator = {args.coordinator}; "
              f"{who}{watchers})")
    else:
        sys.stdout.write(text)
    return 0


def _acl_command(args: argparse.Namespace) -> str:
    """The ``cosim acl`` command that makes these rules again: every option that shapes them."""
    import shlex

    words = ["cosim", "acl", args.system, *(w for run in args.acl_runs for w in ("--run", run))]
    if args.coordinator != "coordinator":
        words += ["--coordinator", args.coordinator]
    words += [w for item in args.supplier for w in ("--supplier", item)]
    words += [w for item in args.watcher for w in ("--watcher", item)]
    if args.by != "cert":
        words += ["--by", args.by]
    return shlex.join(words)


def cmd_plot(args: argparse.Namespace) -> int:
    from .plotting import plot_run

    run_dir = Path(args.run_dir)
    if not (run_dir / "results.csv").is_file():
        raise ConfigError(f"{run_dir} holds no results.csv: give the --out directory of a run")
    for p in plot_run(run_dir):
        print(p)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description="Co-simulation with a boundary condition "
                                     "coordinator (discrete-time sliding-mode control).")
    parser.add_argument("--version", action="version", version=f"cosim-bus {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def bus_flags(p: argparse.ArgumentParser, router_wait: bool = True) -> None:
        g = p.add_argument_group("bus (as in zenoh's own tools)")
        g.add_argument("-m", "--mode", choices=["peer", "client", "router"], help="Zenoh session mode")
        g.add_argument("-e", "--connect", action="append", default=[], metavar="LOCATOR",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
        g.add_argument("-l", "--listen", action="append", default=[], metavar="LOCATOR",
                       help="endpoint to listen on (repeatable)")
        g.add_argument("-c", "--config", metavar="FILE", help="a Zenoh JSON5 configuration file")
        g.add_argument("--multicast-scouting", action="store_true",
                       help="discover peers by multicast (off unless given)")
        if router_wait:  # a router waits for no router
            g.add_argument("--router-wait", type=float, default=30.0, metavar="S",
                           help="in client mode, keep trying to reach the router for S seconds (default 30)")
        g = p.add_argument_group("TLS (endpoints tls/HOST:PORT; see docs/security.md)")
        g.add_argument("--tls-ca", metavar="PEM", help="the CA certificate to trust: a router's certificate "
                       "must be signed by it, and with --tls-cert/--tls-key so must every client's (mutual TLS)")
        g.add_argument("--tls-cert", metavar="PEM", help="this process's certificate (its common name is "
                       "its identity for access control)")
        g.add_argument("--tls-key", metavar="PEM", help="the private key of --tls-cert")

    def system_flags(p: argparse.ArgumentParser) -> None:
        p.add_argument("system", metavar="SYSTEM.toml")
        p.add_argument("--out", metavar="DIR", help="output directory (default: runs/<SYSTEM without .toml>, "
                       "e.g. runs/fig6a for examples/paper/fig6a.toml; files of the same name in two folders "
                       "share it: give one of them --out). The plots and logs/*.log an earlier run left in DIR "
                       "are removed when the new run starts")
        p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                       help="override a value of the system file, e.g. --set coordinator.n=10, an array whole "
                            "(--set subsystem.A.parameters.x0=[1,1,1]); null removes the key, so its default "
                            "applies (repeatable)")
        p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
        p.add_argument("-q", "--quiet", action="store_true", help="print only the outcome")
        p.add_argument("-v", "--verbose", action="store_true",
                       help="print the whole traceback of an exception a subsystem raised (by default the "
                            "failure names the file and line; over zenoh the traceback is in logs/NAME.log)")
        p.add_argument("--wait", type=float, default=30.0, metavar="S",
                       help="seconds to wait for the subsystems to appear (default 30)")
        p.add_argument("--timeout", type=float, default=2.0, metavar="S",
                       help="seconds to wait for each reply before a subsystem counts as hung (default 2)")
        p.add_argument("--reconnect", type=float, default=10.0, metavar="S",
                       help="seconds to wait for a lost router to come back before the run fails (default 10)")
        p.add_argument("--resume-wait", type=float, default=30.0, metavar="S",
                       help="seconds to wait for a lost subsystem that keeps checkpoints (default 30; 0: fail)")
        p.add_argument("--resume", action="store_true",
                       help="go on with the run in --out whose coordinator died (its checkpoint in state/), the "
                            "services restored to the same step from their own checkpoints; same SYSTEM and --set")

    p = sub.add_parser("run", help="run a system: router, one process per subsystem and the coordinator here")
    system_flags(p)
    p.add_argument("--group-by-source", action="store_true",
                   help="one service process per source instead of per subsystem (many identical parts); "
                        "their requests then go in one query per process and step")
    p.add_argument("--transport", choices=["zenoh", "memory"], default="zenoh",
                   help="zenoh: every subsystem its own process on a local bus (default); "
                        "memory: every subsystem in this process")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("coordinate", help="run the coordinator (BCC) against services already on the bus")
    system_flags(p)
    p.add_argument("--run", default="default", metavar="RUN",
                   help="run id shared with the services (default: default)")
    p.add_argument("--stop-services", action="store_true", help="tell the services to stop at the end")
    bus_flags(p)
    p.set_defaults(func=cmd_coordinate)

    p = sub.add_parser("serve", help="serve a subsystem class on the bus (a supplier runs this)")
    p.add_argument("target", metavar="TARGET",
                   help="path/to/file.py:Class, package.module:Class or path/to/part.fmu (an FMU of FMI 2.0 "
                        "or 3.0, Model Exchange or Co-Simulation)")
    p.add_argument("--name", required=True, action="append", metavar="NAME",
                   help="the subsystem's name in the system file; repeat it to serve several instances of the "
                        "class from this one process (the coordinator then sends their step requests in one query)")
    p.add_argument("--run", default="default", metavar="RUN", help="run id to serve (default: default)")
    p.add_argument("--no-publish", action="store_true", help="do not publish outputs after each step")
    p.add_argument("--state-dir", metavar="DIR", help="keep checkpoints here (for a class that can save and "
                   "restore its state), so that the run can resume if this service is restarted")
    p.add_argument("--parent-pid", type=int, metavar="PID", help="the pid of the process that started this one "
                   "(cosim run gives its own): stop when it ends, even if it is killed")
    g = p.add_argument_group("model-extraction budget (see docs/security.md)")
    g.add_argument("--max-queries-per-step", type=int, metavar="N", help="answer at most N z-queries "
                   "(trial inputs at which y^(q) is evaluated; a window counts its samples) per step")
    g.add_argument("--max-window", type=float, metavar="W", help="answer windows of half-width at most W "
                   "along each input (in the inputs' units)")
    bus_flags(p)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("router", help="a Zenoh router (a session in router mode)")
    bus_flags(p, router_wait=False)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("watch", help="print the live status a coordinator publishes for a run")
    p.add_argument("run", metavar="RUN", help="run id")
    p.add_argument("--rows", action="store_true", help="print every results row as well")
    p.add_argument("--follow", action="store_true", help="keep watching after the run ends")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="stop watching after S seconds (exit code 1 if nothing of the run was seen by then)")
    bus_flags(p)
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser("describe", help="print what a system compiles into (boundary variables, constraints "
                       "and their index, ordinary links) without stepping")
    p.add_argument("system", metavar="SYSTEM.toml")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a value of the system file, as for cosim run (repeatable)")
    p.add_argument("--json", action="store_true", help="print the compiled structure as JSON")
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("fmu", help="print what an FMU offers as a subsystem (ports, relative orders, events) and "
                       "a [[subsystem]] table to start from, without loading it")
    p.add_argument("fmu", metavar="PART.fmu")
    p.add_argument("--name", help="the subsystem's name in the table (default: the FMU's model name)")
    p.set_defaults(func=cmd_fmu)

    p = sub.add_parser("plot", help="redraw the PNG plots of a run directory")
    p.add_argument("run_dir", metavar="DIR")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("acl", help="write the router's access-control rules for a system: each supplier's "
                       "keys reachable by the coordinator's identity only (Zenoh JSON5, for router --config)")
    p.add_argument("system", metavar="SYSTEM.toml")
    p.add_argument("--run", dest="acl_runs", action="append", required=True, metavar="RUN",
                   help="run id the services serve (repeatable)")
    p.add_argument("--coordinator", default="coordinator", metavar="ID",
                   help="the coordinator's certificate common name or user name (default: coordinator)")
    p.add_argument("--supplier", action="append", default=[], metavar="NAME=ID",
                   help="the identity of subsystem NAME's service (default: NAME itself; repeatable)")
    p.add_argument("--watcher", action="append", default=[], metavar="ID",
                   help="an identity allowed to follow the run's status and rows with cosim watch (repeatable)")
    p.add_argument("--by", choices=["cert", "username", "both"], default="cert",
                   help="identities are mTLS certificate common names (default), user names, or both")
    p.add_argument("--out", metavar="FILE", help="write the JSON5 here (default: standard output)")
    p.set_defaults(func=cmd_acl)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        problems = _arg_problems(args)
        if problems:
            if getattr(args, "system", None):  # the file's problems too, in the same error
                from .config import load_system

                try:
                    load_system(args.system, getattr(args, "set", []))
                except ConfigError as exc:
                    problems += [f"{args.system}: {p}" for p in exc.problems]
            raise ConfigError(problems)
        return int(args.func(args))
    except ConfigError as exc:
        print(f"cosim: configuration error: {exc}", file=sys.stderr)
        return 2
    except TransportError as exc:
        hint = ""
        if hasattr(args, "connect") and str(exc).startswith("cannot open a Zenoh session"):
            from .security import open_failure_hint

            hint = " " + open_failure_hint(_tls(args), [*args.connect, *args.listen], args.mode)
        print(f"cosim: {exc}{hint}", file=sys.stderr)
        return 1
    except CosimError as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

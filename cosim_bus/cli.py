"""The ``cosim`` command line.

Exit codes: 0 the run completed; 1 it diverged or failed (results so far are on disk); 2 the system
file or the arguments are wrong (nothing ran).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import __version__
from .config import load_system
from .errors import ConfigError, CosimError
from .runtime.coordinator import FaultPolicy

__all__ = ["main"]


def _fmt(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.3g}"


class _ProgressLine:
    """A one-line progress bar with steps/s on a terminal; silent otherwise."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self.last < 0.1 and done < total):
            return
        self.last = now
        rate = done / max(now - self.t0, 1e-9)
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
                      retry=getattr(args, "router_wait", 0.0))


def _print_plan(co: Any, cfg: Any) -> None:
    plan = co.plan
    for s in cfg.subsystems:
        d = co.descriptions[s.name]
        outs = ", ".join(f"{o.name} (q={o.order})" for o in d.outputs)
        print(f"  subsystem {s.name}: {s.source}; outputs {outs}")
    if cfg.junctions:
        from .runtime.junctions import expand_junctions

        for j in expand_junctions(cfg, co.descriptions).compiled:
            who = f"; {', '.join(j.providers)} decide{'s' if len(j.providers) == 1 else ''} its common variable" \
                if j.providers else ""
            print(f"  junction {j.junction} ({j.kind}): {j.case}{who}")
    cons = ", ".join(f"{c} (index {r})" for c, r in zip(plan.constraints, plan.index))
    print(f"  boundary {', '.join(plan.boundary)}; constraints {cons}")
    c = cfg.coordinator
    print(f"  {cfg.run.steps} steps of dt = {cfg.run.dt:g} s to t = {cfg.run.t_end:g} s; "
          f"lambda = {c.lam:g}, n = {c.n}, eps0 = {c.eps0:g}, z-query {c.zquery}")


def _prepare(co: Any, cfg: Any, quiet: bool) -> None:
    """After the handshake, before step 0: refuse a system with junctions whose ds/dz is singular at the
    initial point (a ConfigError naming junction and port), then print the plan."""
    if cfg.junctions:
        from .runtime.junctions import check_initial_jacobian

        check_initial_jacobian(co)
    if not quiet:
        _print_plan(co, cfg)


def _finish(summary: Any, out: Path, plots_wanted: bool) -> int:
    plots = []
    if plots_wanted:
        from .plotting import plot_run

        plots = plot_run(out)
    verdict = "converged" if summary.converged else "did not converge"
    z = ", ".join(f"{k} = {v:.6g}" for k, v in summary.final_z.items())
    print(f"{summary.status}: {summary.message}" if summary.status != "completed" else
          f"completed: {summary.steps} steps in {summary.loop_s:.3g} s ({summary.steps_per_s:,.0f} steps/s), "
          f"{summary.round_trips_per_step:.3g} round trips per step")
    print(f"  {verdict} (tol {summary.tol:g}): late max|g| = {_fmt(summary.late_max_abs_g)}, "
          f"late max|s| = {_fmt(summary.late_max_abs_s)}, max|s| = {_fmt(summary.max_abs_s)}; final {z}")
    if summary.diagnosis and summary.status == "completed":
        print(f"  {summary.diagnosis}")
    files = ["results.csv", "summary.json"] + [p.name for p in plots]
    print(f"  results in {out}/: {', '.join(files)}")
    return 0 if summary.status == "completed" else 1


def cmd_run(args: argparse.Namespace) -> int:
    system = load_system(args.system, args.set)
    cfg = system.config
    out = Path(args.out) if args.out else Path("runs") / Path(args.system).stem
    progress = _ProgressLine(sys.stderr.isatty() and not args.quiet)
    say = (lambda line: None) if args.quiet else print
    try:
        if args.transport == "memory":
            from .runtime.local import memory_coordinator

            co = memory_coordinator(system)
            co.handshake()
            say(f"cosim run {args.system}  (transport: memory, run {co.run_id})")
            _prepare(co, cfg, args.quiet)
            summary = co.run(out, progress)
        else:
            from .runtime.distributed import run_embedded

            say(f"cosim run {args.system}  (transport: zenoh, one process per subsystem)")
            faults = FaultPolicy(reconnect=args.reconnect, resume=args.resume_wait)
            co, summary = run_embedded(system, out, wait=args.wait, timeout=args.timeout, faults=faults,
                                       progress=progress,
                                       report=say, on_ready=lambda c: _prepare(c, cfg, args.quiet))
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=args.system) from None
    return _finish(summary, out, not args.no_plots)


def cmd_coordinate(args: argparse.Namespace) -> int:
    from .runtime.distributed import coordinate

    system = load_system(args.system, args.set)
    out = Path(args.out) if args.out else Path("runs") / Path(args.system).stem
    say = (lambda line: None) if args.quiet else print
    say(f"cosim coordinate {args.system}  (run {args.run!r})")
    try:
        _, summary = coordinate(system, _bus(args), args.run, out, wait=args.wait, timeout=args.timeout,
                                 faults=FaultPolicy(reconnect=args.reconnect, resume=args.resume_wait),
                                 progress=_ProgressLine(sys.stderr.isatty() and not args.quiet), report=say,
                                 stop_services=args.stop_services,
                                 on_ready=lambda c: _prepare(c, system.config, args.quiet))
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=args.system) from None
    return _finish(summary, out, not args.no_plots)


def cmd_serve(args: argparse.Namespace) -> int:
    from .runtime.distributed import serve

    return serve(args.target, args.name, args.run, _bus(args), publish=not args.no_publish,
                 state_dir=Path(args.state_dir) if args.state_dir else None)


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    from .transport.zenoh_bus import open_session

    if not args.listen and not args.config:
        args.listen = ["tcp/127.0.0.1:7447"]
    bus = _bus(args, mode="router")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with open_session(bus):
        print(f"cosim router: listening ({bus.describe()}); Ctrl-C to stop", flush=True)
        while not stop.wait(0.5):
            pass
    print("cosim router: stopped", flush=True)
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    import signal
    import threading

    from .transport.zenoh_bus import open_session, watch_run

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    columns: list[str] = []

    def on_status(info: dict[str, Any]) -> None:
        line = f"[{info.get('status')}] step {info.get('step')}/{info.get('steps_planned')}"
        if info.get("message"):
            line += f": {info['message']}"
        print(line, flush=True)
        if info.get("status") in ("completed", "diverged", "failed") and not args.follow:
            stop.set()

    def on_rows(batch: dict[str, Any]) -> None:
        if not columns:
            columns.extend(batch.get("columns", []))
            if args.rows:
                print("  ".join(columns), flush=True)
        if args.rows:
            for r in batch.get("rows", []):
                print("  ".join("n/a" if v is None else f"{v:.6g}" for v in r), flush=True)

    with open_session(_bus(args)) as session:
        subs = watch_run(session, args.run, on_status, on_rows)
        print(f"cosim watch: run {args.run!r}; waiting for status ...", flush=True)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while not stop.wait(0.2):
            if deadline is not None and time.monotonic() > deadline:
                print("cosim watch: timeout", flush=True)
                break
        for s in subs:
            s.undeclare()
    return 0


def cmd_describe(args: argparse.Namespace) -> int:
    import json

    from .runtime.junctions import describe_system, render
    from .runtime.local import memory_coordinator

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

    def bus_flags(p: argparse.ArgumentParser) -> None:
        g = p.add_argument_group("bus (as in zenoh's own tools)")
        g.add_argument("-m", "--mode", choices=["peer", "client", "router"], help="Zenoh session mode")
        g.add_argument("-e", "--connect", action="append", default=[], metavar="LOCATOR",
                       help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
        g.add_argument("-l", "--listen", action="append", default=[], metavar="LOCATOR",
                       help="endpoint to listen on (repeatable)")
        g.add_argument("-c", "--config", metavar="FILE", help="a Zenoh JSON5 configuration file")
        g.add_argument("--multicast-scouting", action="store_true",
                       help="discover peers by multicast (off unless given)")
        g.add_argument("--router-wait", type=float, default=30.0, metavar="S",
                       help="in client mode, keep trying to reach the router for S seconds (default 30)")

    def system_flags(p: argparse.ArgumentParser) -> None:
        p.add_argument("system", metavar="SYSTEM.toml")
        p.add_argument("--out", metavar="DIR", help="output directory (default: runs/<system name>)")
        p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                       help="override a value of the system file, e.g. --set coordinator.n=10 (repeatable)")
        p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
        p.add_argument("-q", "--quiet", action="store_true", help="print only the outcome")
        p.add_argument("--wait", type=float, default=30.0, metavar="S",
                       help="seconds to wait for the subsystems to appear (default 30)")
        p.add_argument("--timeout", type=float, default=2.0, metavar="S",
                       help="seconds to wait for each reply before a subsystem counts as hung (default 2)")
        p.add_argument("--reconnect", type=float, default=10.0, metavar="S",
                       help="seconds to wait for a lost router to come back before the run fails (default 10)")
        p.add_argument("--resume-wait", type=float, default=30.0, metavar="S",
                       help="seconds to wait for a lost subsystem that keeps checkpoints (default 30; 0: fail)")

    p = sub.add_parser("run", help="run a system: router, one process per subsystem and the coordinator here")
    system_flags(p)
    p.add_argument("--transport", choices=["zenoh", "memory"], default="zenoh",
                   help="zenoh: every subsystem its own process on a local bus (default); "
                        "memory: every subsystem in this process")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("coordinate", help="run the coordinator (BCC) against services already on the bus")
    system_flags(p)
    p.add_argument("--run", default="default", metavar="RUN", help="run id shared with the services")
    p.add_argument("--stop-services", action="store_true", help="tell the services to stop at the end")
    bus_flags(p)
    p.set_defaults(func=cmd_coordinate)

    p = sub.add_parser("serve", help="serve a subsystem class on the bus (a supplier runs this)")
    p.add_argument("target", metavar="TARGET", help="path/to/file.py:Class or package.module:Class")
    p.add_argument("--name", required=True, help="the subsystem's name in the system file")
    p.add_argument("--run", default="default", metavar="RUN", help="run id to serve (default: default)")
    p.add_argument("--no-publish", action="store_true", help="do not publish outputs after each step")
    p.add_argument("--state-dir", metavar="DIR", help="keep checkpoints here (for a class that can save and "
                   "restore its state), so that the run can resume if this service is restarted")
    bus_flags(p)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("router", help="a Zenoh router (a session in router mode)")
    bus_flags(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("watch", help="print the live status a coordinator publishes for a run")
    p.add_argument("run", metavar="RUN", help="run id")
    p.add_argument("--rows", action="store_true", help="print every results row as well")
    p.add_argument("--follow", action="store_true", help="keep watching after the run ends")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="stop watching after S seconds")
    bus_flags(p)
    p.set_defaults(func=cmd_watch)

    p = sub.add_parser("describe", help="print what a system compiles into (boundary variables, constraints "
                       "and their index, ordinary links) without stepping")
    p.add_argument("system", metavar="SYSTEM.toml")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a value of the system file (repeatable)")
    p.add_argument("--json", action="store_true", help="print the compiled structure as JSON")
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("plot", help="redraw the PNG plots of a run directory")
    p.add_argument("run_dir", metavar="DIR")
    p.set_defaults(func=cmd_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"cosim: configuration error: {exc}", file=sys.stderr)
        return 2
    except CosimError as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

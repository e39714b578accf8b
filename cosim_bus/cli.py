"""The ``cosim`` command line.

Exit codes: 0 the run completed; 1 it diverged or failed (results so far are on disk); 2 the system
file or the arguments are wrong (nothing ran).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .config import load_system
from .errors import ConfigError, CosimError

__all__ = ["main"]


def _fmt(v: float | None) -> str:
    return "n/a" if v is None or v != v else f"{v:.3g}"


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


def cmd_run(args: argparse.Namespace) -> int:
    system = load_system(args.system, args.set)
    cfg = system.config
    out = Path(args.out) if args.out else Path("runs") / Path(args.system).stem
    from .runtime.local import memory_coordinator

    co = memory_coordinator(system)
    try:
        plan = co.handshake()
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=args.system) from None
    if not args.quiet:
        print(f"cosim run {args.system}  (transport: {args.transport}, run {co.run_id})")
        for s in cfg.subsystems:
            d = co.descriptions[s.name]
            outs = ", ".join(f"{o.name} (q={o.order})" for o in d.outputs)
            print(f"  subsystem {s.name}: {s.source}; outputs {outs}")
        cons = ", ".join(f"{c} (index {r})" for c, r in zip(plan.constraints, plan.index))
        print(f"  boundary {', '.join(plan.boundary)}; constraints {cons}")
        c = cfg.coordinator
        print(f"  {cfg.run.steps} steps of dt = {cfg.run.dt:g} s to t = {cfg.run.t_end:g} s; "
              f"lambda = {c.lam:g}, n = {c.n}, eps0 = {c.eps0:g}, z-query {c.zquery}")
    summary = co.run(out, _ProgressLine(sys.stderr.isatty() and not args.quiet))
    plots = []
    if not args.no_plots:
        from .plotting import plot_run

        plots = plot_run(out)
    verdict = "converged" if summary.converged else "did not converge"
    z = ", ".join(f"{k} = {v:.6g}" for k, v in summary.final_z.items())
    print(f"{summary.status}: {summary.message}" if summary.status != "completed" else
          f"completed: {summary.steps} steps in {summary.loop_s:.3g} s ({summary.steps_per_s:,.0f} steps/s), "
          f"{summary.round_trips_per_step:.2g} round trips per step")
    print(f"  {verdict} (tol {summary.tol:g}): late max|g| = {_fmt(summary.late_max_abs_g)}, "
          f"late max|s| = {_fmt(summary.late_max_abs_s)}, max|s| = {_fmt(summary.max_abs_s)}; final {z}")
    files = ["results.csv", "summary.json"] + [p.name for p in plots]
    print(f"  results in {out}/: {', '.join(files)}")
    return 0 if summary.status == "completed" else 1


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

    p = sub.add_parser("run", help="run a system file and write results, summary and plots")
    p.add_argument("system", metavar="SYSTEM.toml")
    p.add_argument("--out", metavar="DIR", help="output directory (default: runs/<system name>)")
    p.add_argument("--transport", choices=["memory"], default="memory",
                   help="memory: every subsystem in this process (default)")
    p.add_argument("--set", action="append", default=[], metavar="TABLE.KEY=VALUE",
                   help="override a value of the system file, e.g. --set coordinator.n=10 (repeatable)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the outcome")
    p.set_defaults(func=cmd_run)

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

"""Per-step cost of the paper example over the memory transport, Zenoh exact and Zenoh window, beside
the raw Zenoh fan-out round trip (a bare get to two queryables) measured in the same run.

    python bench/bench_paper.py [--steps 2000] [--repeat 3] [--case fig6c] [--write]

Prints a markdown table; ``--write`` also stores it in bench/README.md (between the markers) and the
numbers in bench/results.json. Zenoh runs use the embedded topology of ``cosim run``: the coordinator's
session is the router, each subsystem a ``cosim serve`` child in client mode.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import procstat
from echo_service import burn

from cosim_bus.config import load_system
from cosim_bus.runtime.distributed import free_port, run_embedded
from cosim_bus.runtime.local import run_memory

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def raw_fanout_rtt(samples: int = 3000, service_burn: int = 0, coordinator_burn: int = 0) -> tuple[float, float]:
    """Median µs of one round of concurrent gets to two bare queryables (same topology as cosim run), and
    the CPU µs one round costs in all three processes.

    With ``service_burn`` the queryables run that many iterations of ``echo_service.burn`` before replying,
    with ``coordinator_burn`` this process runs them after each round (stand-ins for the work of a step)."""
    import zenoh

    from cosim_bus.transport.zenoh_bus import BusOptions, open_session, wait_for_subsystems

    locator = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(BusOptions(mode="router", listen=(locator,)))
    keys = ["cosim/bench/sub/A/echo", "cosim/bench/sub/B/echo"]
    procs = [subprocess.Popen([sys.executable, str(HERE / "echo_service.py"), k, locator, str(service_burn)])
             for k in keys]
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            alive = {str(r.ok.key_expr) for r in session.liveliness().get("cosim/bench/sub/*/echo/alive")
                     if r.ok is not None}
            if len(alive) == 2:
                break
            time.sleep(0.1)
        queriers = [session.declare_querier(k, target=zenoh.QueryTarget.ALL,
                                            consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0)
                    for k in keys]
        payload = b"x" * 120
        times = []
        cpu0 = 0.0
        for i in range(samples + 300):
            if i == 300:
                cpu0 = procstat.cpu_all()
            t0 = time.perf_counter()
            pending = [q.get(payload=payload) for q in queriers]
            got = sum(1 for h in pending for r in h if r.ok is not None)
            if got != 2:
                raise RuntimeError(f"echo round {i}: {got} replies")
            if coordinator_burn:
                burn(coordinator_burn)
            times.append(time.perf_counter() - t0)
        cpu = (procstat.cpu_all() - cpu0) / samples * 1e6
        return statistics.median(times[300:]) * 1e6, cpu
    finally:
        for p in procs:
            p.terminate()
            p.wait(5)
        session.close()
        del wait_for_subsystems


def one(case: str, transport: str, zquery: str, steps: int) -> dict[str, float]:
    dt = 0.1
    system = load_system(ROOT / "examples" / "paper" / f"{case}.toml",
                         [f"run.t_end={steps * dt}", f"coordinator.zquery={zquery}"])
    cpu: dict[int, float] = {}

    def progress(done: int, total: int) -> None:  # CPU of every process over the steps, start-up left out
        if done in (1, total):
            cpu[done] = procstat.cpu_all()

    with tempfile.TemporaryDirectory() as tmp:
        if transport == "memory":
            s = run_memory(system, Path(tmp), progress)
        else:
            _, s = run_embedded(system, Path(tmp), progress=progress)
    assert s.status == "completed", s.message
    return {"steps_per_s": s.steps_per_s, "us_per_step": 1e6 * s.loop_s / s.steps,
            "round_trips_per_step": s.round_trips / s.steps, "window_fallbacks": s.window_fallbacks,
            "cpu_us_per_step": (cpu[steps] - cpu[1]) / (steps - 1) * 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="fig6c", help="paper case (default fig6c: lambda 0.1, n = 10)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per row; the best is kept")
    ap.add_argument("--write", action="store_true", help="update bench/README.md and bench/results.json")
    args = ap.parse_args()

    rtt, rtt_cpu = min(raw_fanout_rtt() for _ in range(args.repeat))
    rows = []
    for transport, zquery in (("memory", "exact"), ("memory", "window"), ("zenoh", "exact"), ("zenoh", "window")):
        best = min((one(args.case, transport, zquery, args.steps) for _ in range(args.repeat)),
                   key=lambda r: r["us_per_step"])
        best["ratio_to_raw_rtt"] = best["us_per_step"] / rtt if transport == "zenoh" else None
        rows.append({"transport": transport, "zquery": zquery, **best})
    n = load_system(ROOT / "examples" / "paper" / f"{args.case}.toml").config.coordinator.n
    cmd = f"python bench/bench_paper.py --case {args.case} --steps {args.steps} --repeat {args.repeat}"
    lines = [f"Paper example `{args.case}` (n = {n}), {args.steps} steps, best of {args.repeat}; "
             f"{platform.python_implementation()} {platform.python_version()}, {os.cpu_count()} cores.",
             "", f"Raw Zenoh fan-out round trip (bare get to two queryables, same topology): "
             f"**{rtt:.0f} µs** median, using {rtt_cpu:.0f} µs of CPU per round in the three processes.", "",
             "| transport | z-query | steps/s | µs/step | CPU µs/step | round trips/step | window fallbacks "
             "| µs/step ÷ raw RTT |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ratio = "" if r["transport"] == "memory" else f"{r['ratio_to_raw_rtt']:.2f}"
        lines.append(f"| {r['transport']} | {r['zquery']} | {r['steps_per_s']:,.0f} | {r['us_per_step']:.0f} | "
                     f"{r['cpu_us_per_step']:.0f} | {r['round_trips_per_step']:.2f} | {r['window_fallbacks']} "
                     f"| {ratio} |")
    table = "\n".join(lines)
    print(f"$ {cmd}\n\n{table}")
    if args.write:
        (HERE / "results.json").write_text(json.dumps({"command": cmd, "raw_rtt_us": rtt,
                                                       "raw_rtt_cpu_us": rtt_cpu, "rows": rows,
                                                       "case": args.case, "n": n}, indent=2) + "\n")
        readme = HERE / "README.md"
        text = readme.read_text() if readme.exists() else "<!-- paper:begin -->\n<!-- paper:end -->\n"
        head, _, rest = text.partition("<!-- paper:begin -->")
        _, _, tail = rest.partition("<!-- paper:end -->")
        readme.write_text(f"{head}<!-- paper:begin -->\n```\n$ {cmd}\n```\n\n{table}\n<!-- paper:end -->{tail}")


if __name__ == "__main__":
    main()

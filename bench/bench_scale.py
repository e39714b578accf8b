"""Per-step cost of m identical branches on one junction (examples/scale/generate.py), m = 2 ... 32, over
the memory transport and over Zenoh with one process per subsystem (the embedded default of `cosim run`).

    python bench/bench_scale.py [--ms 2 4 8 16 32] [--forms vector scalar] [--steps 300] [--repeat 3]
                                [--write]

For each Zenoh run it also splits a step into the coordinator's own work between exchanges and the
exchange itself (sending and waiting for every reply; a stopwatch around the transport's exchange), and
reads the CPU time and memory of the coordinator's process and of every service process from /proc,
from the end of the handshake to the last step. Prints a markdown table; ``--write`` stores it in
bench/README.md (between the scale markers, under its own heading) and the numbers in bench/scale.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import procstat

import cosim_bus.transport.zenoh_bus as zb
from cosim_bus.config import load_system
from cosim_bus.runtime.distributed import run_embedded
from cosim_bus.runtime.local import run_memory

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _load_generator() -> Any:
    import importlib.util

    spec = importlib.util.spec_from_file_location("scale_generate", ROOT / "examples" / "scale" / "generate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


generate = _load_generator()


class _Stopwatch:
    """Times the coordinator's exchanges (from sending a round of requests to the last reply; its own
    bookkeeping of the previous step runs in between) and its work from the replies to the next requests."""

    def __init__(self) -> None:
        self.exchange: list[float] = []
        self.between: list[float] = []
        self.last = self.sent = 0.0
        self.original = zb.ZenohTransport.send, zb.ZenohTransport.collect

    def __enter__(self) -> _Stopwatch:
        watch, (send, collect) = self, self.original

        def timed_send(transport: zb.ZenohTransport, phase: Any, requests: Any) -> Any:
            watch.sent = time.perf_counter()
            if watch.last and phase != "describe":
                watch.between.append(watch.sent - watch.last)
            return send(transport, phase, requests)

        def timed_collect(transport: zb.ZenohTransport, handle: Any) -> dict[str, bytes]:
            out = collect(transport, handle)
            watch.last = time.perf_counter()
            watch.exchange.append(watch.last - watch.sent)
            return out

        zb.ZenohTransport.send = timed_send  # type: ignore[method-assign]
        zb.ZenohTransport.collect = timed_collect  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc: object) -> None:
        zb.ZenohTransport.send, zb.ZenohTransport.collect = self.original  # type: ignore[method-assign]


def one(m: int, form: str, steps: int, work: Path, grouped: bool = False) -> dict[str, Any]:
    path = generate.write(m, work / f"m{m}_{form}.toml", form, t_end=steps * 0.01)
    system = load_system(path)
    load_before = os.getloadavg()[0]
    mem = run_memory(system, work / "mem")
    assert mem.status == "completed", mem.message
    marks: dict[str, Any] = {}
    t_start = time.perf_counter()

    def ready(_co: Any) -> None:
        marks["ready"] = time.perf_counter() - t_start
        kids = procstat.children()
        marks["pids"] = kids
        marks["cpu0"] = sum(procstat.cpu(p) for p in kids)
        marks["self0"] = procstat.cpu()

    def progress(done: int, total: int) -> None:
        if done == total:
            kids = marks["pids"]
            marks["cpu1"] = sum(procstat.cpu(p) for p in kids)
            marks["self1"] = procstat.cpu()
            rss = [procstat.rss_mb(p) for p in kids]
            marks["rss_max"], marks["rss_sum"] = max(rss), sum(rss)
            marks["rss_self"] = procstat.rss_mb(os.getpid())

    with _Stopwatch() as watch:
        _, bus = run_embedded(system, work / "bus", wait=300, timeout=10.0, on_ready=ready, progress=progress,
                              group_by_source=grouped)
    assert bus.status == "completed", bus.message
    n_sub = m + 1
    return {
        "form": form, "m": m, "subsystems": n_sub, "processes": len(marks["pids"]), "boundary": len(bus.final_z),
        "steps": bus.steps, "queries_per_step": bus.queries_per_step,
        "memory_ms": 1e3 * mem.loop_s / mem.steps, "zenoh_ms": 1e3 * bus.loop_s / bus.steps,
        "round_trips_per_step": bus.round_trips_per_step, "window_fallbacks": bus.window_fallbacks,
        "between_ms": 1e3 * statistics.median(watch.between),
        "exchange_ms": 1e3 * statistics.median(watch.exchange),
        "coordinator_cpu_ms": 1e3 * (marks["self1"] - marks["self0"]) / bus.steps,
        "services_cpu_ms": 1e3 * (marks["cpu1"] - marks["cpu0"]) / bus.steps,
        "per_service_cpu_us": 1e6 * (marks["cpu1"] - marks["cpu0"]) / bus.steps / n_sub,
        "service_rss_mb": marks["rss_max"], "services_rss_mb": marks["rss_sum"],
        "coordinator_rss_mb": marks["rss_self"], "startup_s": marks["ready"],
        "late_max_abs_g": bus.late_max_abs_g, "converged": bus.converged,
        "load": max(load_before, os.getloadavg()[0]),
    }


COLUMNS = [("form", "form", ""), ("m", "m", "d"), ("boundary", "z", "d"), ("processes", "service processes", "d"),
           ("memory_ms", "memory ms/step", ".2f"), ("zenoh_ms", "**zenoh ms/step**", ".2f"),
           ("round_trips_per_step", "round trips/step", ".2f"), ("queries_per_step", "bus queries/step", ".2f"),
           ("between_ms", "coordinator work ms", ".2f"), ("exchange_ms", "exchange ms", ".2f"),
           ("coordinator_cpu_ms", "coordinator CPU ms/step", ".2f"),
           ("services_cpu_ms", "services CPU ms/step", ".2f"),
           ("per_service_cpu_us", "µs CPU per subsystem", ".0f"),
           ("service_rss_mb", "RSS per service MB", ".0f"), ("services_rss_mb", "RSS all services MB", ".0f"),
           ("startup_s", "start-up s", ".1f"), ("load", "load avg", ".1f")]


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| " + " | ".join(h for _, h, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(format(r[k], f) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ms", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    ap.add_argument("--forms", nargs="+", choices=["vector", "scalar"], default=["vector", "scalar"])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=3, help="runs per row; the fastest over Zenoh is kept")
    ap.add_argument("--layouts", nargs="+", choices=["per-subsystem", "grouped"],
                    default=["per-subsystem", "grouped"],
                    help="one service process per subsystem, or the branches in one (cosim run --group-by-source)")
    ap.add_argument("--write", action="store_true", help="update bench/README.md and bench/scale.json")
    args = ap.parse_args()
    rows = []
    for layout in args.layouts:
        for form in args.forms:
            for m in args.ms:
                tries = []
                for _ in range(args.repeat):
                    with tempfile.TemporaryDirectory() as tmp:
                        tries.append(one(m, form, args.steps, Path(tmp), grouped=layout == "grouped"))
                rows.append(min(tries, key=lambda r: r["zenoh_ms"]))
                print(f"  {layout} {form} m = {m}: {rows[-1]['zenoh_ms']:.2f} ms/step over zenoh", file=sys.stderr,
                      flush=True)
    cmd = (f"python bench/bench_scale.py --ms {' '.join(map(str, args.ms))} --forms {' '.join(args.forms)} "
           f"--layouts {' '.join(args.layouts)} --steps {args.steps} --repeat {args.repeat}")
    head = (f"m branches and a current source on one junction, {args.steps} steps of dt = 0.01 s, window "
            f"z-query, n = 5, best of {args.repeat}; {platform.python_implementation()} "
            f"{platform.python_version()}, {os.cpu_count()} cores; 'load avg' is the 1-minute load average "
            "around the kept run (other work on the machine shows there). "
            "vector: m capacitive branches decide the voltage (m boundary variables, an m x m Jacobian); "
            "scalar: m inductive branches (one boundary variable). Service processes: one per subsystem "
            "(m + 1), or 2 with `--group-by-source` (the m branches in one process, their requests in one "
            "batch query per step).")
    text = f"{head}\n\n{table(rows)}"
    print(f"$ {cmd}\n\n{text}")
    if args.write:
        (HERE / "scale.json").write_text(json.dumps({"command": cmd, "rows": rows}, indent=2) + "\n")
        readme = HERE / "README.md"
        body = readme.read_text() if readme.exists() else ""
        block = f"<!-- scale:begin -->\n```\n$ {cmd}\n```\n\n{text}\n<!-- scale:end -->"
        if "<!-- scale:begin -->" in body:
            before, _, rest = body.partition("<!-- scale:begin -->")
            _, _, after = rest.partition("<!-- scale:end -->")
            body = before + block + after
        else:
            body = body.rstrip("\n") + "\n\n## Scale: m branches on one junction\n\n" + block + "\n"
        readme.write_text(body)


if __name__ == "__main__":
    main()

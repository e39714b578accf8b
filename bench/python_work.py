"""What a microsecond of Python work costs on the bus: the raw round trip with work added on each side.

    python bench/python_work.py [--samples 2000] [--write]

The raw fan-out round trip of ``bench_paper.py`` (a get to two bare queryables, the topology of
``cosim run``), repeated with a fixed amount of plain Python work (``echo_service.burn``) in each
queryable before it replies and in the coordinator's process after each round. The work is sized by
its time in a tight loop in one process ("hot"). The table shows how much longer a round gets per
microsecond of hot work: a step's Python work costs that many times its in-process time on the bus.
``--write`` stores the table in bench/README.md (between the markers).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

from bench_paper import raw_fanout_rtt
from echo_service import burn

HERE = Path(__file__).resolve().parent
# (µs of hot work in each queryable, µs of hot work in the coordinator's process) per round
CASES = [(0, 0), (25, 0), (50, 0), (100, 0), (0, 50), (0, 100), (50, 50), (50, 100)]


def hot_us_per_iteration() -> float:
    """µs per iteration of :func:`burn` in a tight loop (the median of 300 timings of 2000 iterations)."""
    times = []
    for _ in range(300):
        t0 = time.perf_counter()
        burn(2000)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6 / 2000


def after_sleep_us(iterations: int, sleep: float = 0.0005) -> float:
    """Median µs of ``burn(iterations)`` right after a sleep of ``sleep`` s, in this process."""
    times = []
    for _ in range(1000):
        time.sleep(sleep)
        t0 = time.perf_counter()
        burn(iterations)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[100:]) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000, help="rounds per case")
    ap.add_argument("--write", action="store_true", help="store the table in bench/README.md")
    args = ap.parse_args()
    per = hot_us_per_iteration()
    rows = []
    base = None
    for service_us, coordinator_us in CASES:
        rtt, cpu = raw_fanout_rtt(args.samples, round(service_us / per), round(coordinator_us / per))
        base = rtt if base is None else base
        work = service_us + coordinator_us  # on the critical path: the two queryables work in parallel
        factor = (rtt - base) / work if work else float("nan")
        rows.append((service_us, coordinator_us, rtt, rtt - base, factor, cpu))
        print(f"  service {service_us:3d} µs, coordinator {coordinator_us:3d} µs: round {rtt:5.0f} µs", flush=True)
    cold = after_sleep_us(round(50 / per))
    lines = [
        "```",
        f"$ python bench/python_work.py --samples {args.samples}",
        "```",
        "",
        f"{args.samples} rounds per case, median; CPython {platform.python_version()}, 2 cores. Work is plain "
        f"Python (`echo_service.burn`, {per * 1000:.0f} µs per 1000 iterations in a tight loop).",
        "",
        "| hot work in each queryable µs | hot work in the coordinator µs | round µs | added µs | "
        "added ÷ hot work | CPU µs per round, all processes |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for service_us, coordinator_us, rtt, added, factor, cpu in rows:
        ratio = "" if factor != factor else f"{factor:.1f}"
        lines.append(f"| {service_us} | {coordinator_us} | {rtt:.0f} | {added:.0f} | {ratio} | {cpu:.0f} |")
    lines += ["", f"The same 50 µs of work right after a 0.5 ms sleep, in one process: {cold:.0f} µs."]
    table = "\n".join(lines)
    print(table)
    if args.write:
        readme = HERE / "README.md"
        text = readme.read_text()
        begin, end = "<!-- work:begin -->", "<!-- work:end -->"
        if begin not in text:
            raise SystemExit(f"{readme} has no {begin} marker")
        head, rest = text.split(begin, 1)
        readme.write_text(head + begin + "\n" + table + "\n" + end + rest.split(end, 1)[1])


if __name__ == "__main__":
    main()

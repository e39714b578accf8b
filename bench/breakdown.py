"""Where a step's time goes over Zenoh: the coordinator's own work, sending, waiting, the services.

    python bench/breakdown.py [--case fig6c] [--steps 2000] [--zquery window]

Runs the embedded topology with services that time each request (bench/timed_service.py) and a
stopwatch around every exchange of the coordinator.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cosim_bus.transport.zenoh_bus as zb
from cosim_bus.config import load_system
from cosim_bus.runtime.distributed import coordinate, free_port

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="fig6c")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--zquery", default="window", choices=["window", "exact"])
    args = ap.parse_args()

    sends: list[float] = []
    waits: list[float] = []
    between: list[float] = []
    last = [0.0]
    send, collect = zb.ZenohTransport.send, zb.ZenohTransport.collect

    def timed_send(self: zb.ZenohTransport, phase: str, requests: dict[str, bytes]) -> object:
        t0 = time.perf_counter()
        if last[0]:
            between.append(t0 - last[0])
        handle = send(self, phase, requests)  # type: ignore[arg-type]
        sends.append(time.perf_counter() - t0)
        last[1:] = [time.perf_counter()]
        return handle

    def timed_collect(self: zb.ZenohTransport, handle: object) -> dict[str, bytes]:
        t1 = time.perf_counter()
        out = collect(self, handle)  # type: ignore[arg-type]
        last[0] = t2 = time.perf_counter()
        waits.append(t2 - t1)
        return out

    zb.ZenohTransport.send = timed_send  # type: ignore[method-assign]
    zb.ZenohTransport.collect = timed_collect  # type: ignore[method-assign]
    system = load_system(ROOT / "examples" / "paper" / f"{args.case}.toml",
                         [f"run.t_end={args.steps * 0.1}", f"coordinator.zquery={args.zquery}"])
    locator = f"tcp/127.0.0.1:{free_port()}"
    bus = zb.BusOptions(mode="router", listen=(locator,))
    session = zb.open_session(bus)
    procs = [subprocess.Popen([sys.executable, str(HERE / "timed_service.py"),
                               str(ROOT / "services" / f"paper_{n.lower()}.py") + f":Subsystem{n}", n, "bd",
                               locator], stdout=subprocess.PIPE, text=True) for n in "AB"]
    with tempfile.TemporaryDirectory() as tmp:
        _, summary = coordinate(system, bus, "bd", Path(tmp), session=session, stop_services=True, wait=30)
    session.close()
    med = lambda v: statistics.median(v[100:]) * 1e6  # noqa: E731
    print(f"$ python bench/breakdown.py --case {args.case} --steps {args.steps} --zquery {args.zquery}")
    print(f"{summary.steps} steps, {1e6 * summary.loop_s / summary.steps:.0f} µs/step, "
          f"{summary.round_trips / summary.steps:.2f} round trips/step")
    print(f"  coordinator: from the replies to the next requests   {med(between):6.0f} µs")
    print(f"  sending the requests (2 Querier.get)                 {med(sends):6.0f} µs")
    print(f"  collecting both replies (own bookkeeping overlapped) {med(waits):6.0f} µs")
    for p in procs:
        out, _ = p.communicate(timeout=30)
        print("  " + out.strip())


if __name__ == "__main__":
    main()

"""Where a step's time goes over Zenoh: the coordinator's own work, sending, waiting, the services.

    python bench/breakdown.py [--case fig6c] [--steps 2000] [--zquery window] [--zenoh PATH=JSON ...]

Runs the embedded topology with services that time each request (bench/timed_service.py) and a
stopwatch around every exchange of the coordinator; then the same steps in one process (memory
transport), split into the coordinator's work and each service's, for comparison. ``--zenoh`` sets a
Zenoh configuration value in every session of the run, e.g. ``--zenoh transport/unicast/lowlatency=true
--zenoh transport/unicast/qos/enabled=false``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cosim_bus.transport.zenoh_bus as zb
from cosim_bus.config import load_system
from cosim_bus.runtime import service as service_module
from cosim_bus.runtime.distributed import coordinate, free_port
from cosim_bus.runtime.local import memory_coordinator

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="fig6c")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--zquery", default="window", choices=["window", "exact"])
    ap.add_argument("--zenoh", action="append", default=[], metavar="PATH=JSON",
                    help="a Zenoh configuration value for every session, e.g. transport/unicast/lowlatency=true")
    args = ap.parse_args()
    extra = tuple((path, json.loads(value)) for path, _, value in (z.partition("=") for z in args.zenoh))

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
    bus = zb.BusOptions(mode="router", listen=(locator,), extra=extra)
    session = zb.open_session(bus)
    procs = [subprocess.Popen([sys.executable, str(HERE / "timed_service.py"),
                               str(ROOT / "services" / f"paper_{n.lower()}.py") + f":Subsystem{n}", n, "bd",
                               locator, *args.zenoh], stdout=subprocess.PIPE, text=True) for n in "AB"]
    with tempfile.TemporaryDirectory() as tmp:
        _, summary = coordinate(system, bus, "bd", Path(tmp), session=session, stop_services=True, wait=30)
    session.close()
    med = lambda v: statistics.median(v[100:]) * 1e6  # noqa: E731
    flags = "".join(f" --zenoh {z}" for z in args.zenoh)
    print(f"$ python bench/breakdown.py --case {args.case} --steps {args.steps} --zquery {args.zquery}{flags}")
    print(f"{summary.steps} steps, {1e6 * summary.loop_s / summary.steps:.0f} µs/step, "
          f"{summary.round_trips / summary.steps:.2f} round trips/step")
    print(f"  coordinator: from the replies to the next requests   {med(between):6.0f} µs")
    print(f"  sending the requests (2 Querier.get)                 {med(sends):6.0f} µs")
    print(f"  collecting both replies (own bookkeeping overlapped) {med(waits):6.0f} µs")
    for p in procs:
        out, _ = p.communicate(timeout=30)
        print("  " + out.strip())
    in_one_process(system)


def in_one_process(system: object) -> None:
    """The same steps over the memory transport: the coordinator's work and each service's, in a tight loop."""
    handle = service_module.SubsystemService.handle
    spent: dict[str, list[float]] = {}

    def timed(self: service_module.SubsystemService, payload: bytes, expect: str | None = None) -> bytes:
        t0 = time.perf_counter()
        reply = handle(self, payload, expect)
        spent.setdefault(self.name, []).append(time.perf_counter() - t0)
        return reply

    service_module.SubsystemService.handle = timed  # type: ignore[method-assign]
    try:
        co = memory_coordinator(system)  # type: ignore[arg-type]
        co.handshake()
        with tempfile.TemporaryDirectory() as tmp:
            summary = co.run(Path(tmp))
    finally:
        service_module.SubsystemService.handle = handle  # type: ignore[method-assign]
    per_step = 1e6 * summary.loop_s / summary.steps
    services = {n: 1e6 * sum(v) / summary.steps for n, v in spent.items()}
    print(f"in one process (memory transport): {per_step:.0f} µs/step; coordinator "
          f"{per_step - sum(services.values()):.0f} µs, " + ", ".join(f"{n} {v:.0f} µs" for n, v in services.items()))


if __name__ == "__main__":
    main()

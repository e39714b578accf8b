"""``cosim serve`` with a stopwatch around every request: prints the median handling time at exit, and
the median time of the decoding of a request inside it, beside the same decoding in a tight loop.

    python bench/timed_service.py TARGET NAME RUN LOCATOR [PATH=JSON ...]

Each PATH=JSON sets a Zenoh configuration value of its session (as breakdown.py's --zenoh).
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from cosim_bus.runtime import service as service_module
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.service import SubsystemService
from cosim_bus.transport.zenoh_bus import BusOptions, ServiceHost, open_session

_decode = service_module.decode
decodes: list[float] = []
last: list[bytes] = [b""]


def timed_decode(data: bytes) -> object:
    t0 = time.perf_counter()
    try:
        return _decode(data)
    finally:
        decodes.append(time.perf_counter() - t0)
        last[0] = data


def in_a_loop(data: bytes, rounds: int = 2000) -> float:
    """Median seconds of decoding ``data`` over and over in this process."""
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        _decode(data)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class TimedService(SubsystemService):
    def __init__(self, *args: object) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.times: list[float] = []

    def handle(self, payload: bytes, expect: str | None = None) -> bytes:
        t0 = time.perf_counter()
        reply = super().handle(payload, expect)
        self.times.append(time.perf_counter() - t0)
        return reply


if __name__ == "__main__":
    target, name, run, locator = sys.argv[1:5]
    extra = tuple((path, json.loads(value)) for path, _, value in (a.partition("=") for a in sys.argv[5:]))
    service_module.decode = timed_decode  # type: ignore[assignment]
    service = TimedService(load_class(target, Path.cwd()), name)
    with open_session(BusOptions(mode="client", connect=(locator,), retry=10.0, extra=extra)) as s, \
            ServiceHost(s, service, run) as host:
        host.wait(600)
    print(f"{name}: {len(service.times)} requests, median {statistics.median(service.times[100:]) * 1e6:.0f} µs "
          f"inside the service (decoding the request {statistics.median(decodes[100:]) * 1e6:.0f} µs of it; "
          f"the same decoding in a loop: {in_a_loop(last[0]) * 1e6:.0f} µs)", flush=True)

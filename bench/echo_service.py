"""A bare Zenoh queryable that answers every query with its payload: the raw round-trip baseline.

Run as ``python bench/echo_service.py KEY LOCATOR [BURN]``; it joins the bus the same way ``cosim serve``
does (client mode, multicast scouting off) and stays until terminated. With BURN > 0 it runs
:func:`burn` (BURN iterations of plain Python) before each reply: a stand-in for a service's own work.
"""

from __future__ import annotations

import signal
import sys
import threading

from cosim_bus.transport.zenoh_bus import BusOptions, open_session


def burn(iterations: int) -> float:
    """A fixed amount of plain Python work (arithmetic and a small dict), as interpreted code does it."""
    seen: dict[int, float] = {}
    total = 0.0
    for i in range(iterations):
        total += i * 0.5
        seen[i & 15] = total
    return total


def main(key: str, locator: str, iterations: int = 0) -> None:
    import zenoh

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(BusOptions(mode="client", connect=(locator,), retry=10.0)) as session:

        def on_query(query: zenoh.Query) -> None:
            if iterations:
                burn(iterations)
            query.reply(key, query.payload.to_bytes() if query.payload is not None else b"")
            query.drop()

        session.declare_queryable(key, on_query)
        session.liveliness().declare_token(key + "/alive")
        while not stop.wait(0.5):
            pass


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 0)

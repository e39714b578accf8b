"""A service that answers in another protocol version, to test the handshake (run as a script)."""

from __future__ import annotations

import sys
from pathlib import Path

from cosim_bus.protocol import decode, encode
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.service import SubsystemService
from cosim_bus.transport.zenoh_bus import BusOptions, ServiceHost, open_session


class OldService(SubsystemService):
    def handle(self, payload: bytes, expect: str | None = None) -> bytes:
        return encode(decode(super().handle(payload, expect)).model_copy(update={"protocol": 99}))


if __name__ == "__main__":
    target, name, run, locator = sys.argv[1:5]
    service = OldService(load_class(target, Path.cwd()), name)
    with open_session(BusOptions(mode="client", connect=(locator,))) as s, ServiceHost(s, service, run) as h:
        h.wait(60)

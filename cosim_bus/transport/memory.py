"""In-process transport: each subsystem is a service (``SubsystemService``) in this process.

Requests still go through the codec, so a run in memory exercises the same messages and the same service
code as a run on the bus, only without the network. Deterministic; used by most tests.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..errors import SubsystemUnavailable
from .base import Phase, Service, Transport

__all__ = ["MemoryTransport"]


class MemoryTransport(Transport):
    """Calls each service's handler in turn (they are in this process, so "in parallel" is moot)."""

    def __init__(self, services: Mapping[str, Service]) -> None:
        self.services = dict(services)

    def exchange(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        missing = [n for n in requests if n not in self.services]
        if missing:
            raise SubsystemUnavailable(f"no subsystem service named {', '.join(missing)} in this process",
                                       subsystem=missing[0])
        return {name: self.services[name].handle(payload, expect=phase) for name, payload in requests.items()}

    def close(self) -> None:
        self.services.clear()

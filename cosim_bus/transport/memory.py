"""In-process transport: each subsystem is a service (``SubsystemService``) in this process.

Requests still go through the codec, so a run in memory exercises the same messages and the same service
code as a run on the bus, only without the network. Deterministic; used by most tests.

A service logs the traceback of an exception its supplier's code raised (its error reply names the file and
the line). On the bus that log is the service process's own (``logs/NAME.log`` under ``cosim run``); here it
is this process's, and goes where this process's logging sends it (``cosim run --verbose``: stderr), never to
Python's last-resort handler, which would print it to stderr before the run's one-line error.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

from ..errors import SubsystemUnavailable
from .base import Phase, Service, Transport

__all__ = ["MemoryTransport"]

#: The package's logger: a handler on it, while the services answer, keeps their records from the last resort.
_PACKAGE_LOG = "cosim_bus"


class MemoryTransport(Transport):
    """Calls each service's handler in turn (they are in this process, so "in parallel" is moot)."""

    def __init__(self, services: Mapping[str, Service]) -> None:
        self.services = dict(services)

    def exchange(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        missing = [n for n in requests if n not in self.services]
        if missing:
            raise SubsystemUnavailable(f"no subsystem service named {', '.join(missing)} in this process",
                                       subsystem=missing[0])
        # a handler that drops them: the records still reach any handler the application set up (they propagate
        # to the root logger), but with none there Python no longer falls back to printing them
        log, held = logging.getLogger(_PACKAGE_LOG), logging.NullHandler()
        log.addHandler(held)
        try:
            return {name: self.services[name].handle(payload, expect=phase) for name, payload in requests.items()}
        finally:
            log.removeHandler(held)

    def close(self) -> None:
        self.services.clear()

"""The transport interface: how the coordinator reaches its subsystems.

A transport moves request bytes to named subsystems and brings their reply bytes back. It knows nothing
of the protocol's content, so the coordinator cannot tell a local subsystem from a remote one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal, Protocol

__all__ = ["Phase", "Transport"]

#: Which queryable a request goes to.
Phase = Literal["describe", "step", "top", "restore"]


class Transport(Protocol):
    """Fan-out of requests to subsystems, waiting for every reply."""

    def exchange(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        """Send ``requests[name]`` to each named subsystem at once and return every reply by name.

        Raises
        ------
        SubsystemUnavailable
            Naming the subsystems that did not reply.
        TransportError
            When the bus itself failed.
        """
        ...

    def close(self) -> None:
        """Release what the transport holds. Safe to call twice."""
        ...

"""The transport interface: how the coordinator reaches its subsystems.

A transport moves request bytes to named subsystems and brings their reply bytes back. It knows nothing
of the protocol's content, so the coordinator cannot tell a local subsystem from a remote one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, Protocol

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

    def send(self, phase: Phase, requests: Mapping[str, bytes]) -> Any:
        """Send the requests and return at once: a handle for :meth:`collect`, which waits for the replies.

        ``collect(send(phase, requests))`` is ``exchange(phase, requests)``; in between the caller may do
        work of its own while the subsystems do theirs.
        """
        ...

    def collect(self, handle: Any) -> dict[str, bytes]:
        """Wait for every reply to the requests behind ``handle``; raises as :meth:`exchange` does."""
        ...

    def close(self) -> None:
        """Release what the transport holds. Safe to call twice."""
        ...

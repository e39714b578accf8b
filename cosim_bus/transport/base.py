"""The transport interface: how the coordinator reaches its subsystems, and how a host serves them.

A transport moves request bytes to named subsystems and brings their reply bytes back. It knows nothing
of the protocol's content, so the coordinator cannot tell a local subsystem from a remote one.

:class:`Transport` declares everything the coordinator may ask of one (as httpx's ``BaseTransport`` does):
a subclass implements :meth:`~Transport.exchange` and overrides what it can do better than the defaults
(sending ahead, telling a dead subsystem from a lost bus, batching the requests of subsystems one process
serves). A host, on the other side, serves a :class:`Service`: anything with a name that answers request
bytes with reply bytes, so the transport never imports the runtime that implements it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, Protocol

__all__ = ["Phase", "Transport", "Service"]

#: Which queryable a request goes to.
Phase = Literal["describe", "step", "top", "restore"]


class Service(Protocol):
    """What a host serves: a subsystem's request handler (``cosim_bus.runtime.service.SubsystemService``)."""

    name: str

    def handle(self, payload: bytes, expect: str | None = None) -> bytes:
        """The encoded reply to one encoded request; ``expect``: the kind the key it came on serves."""
        ...


class Transport:
    """Fan-out of requests to subsystems, waiting for every reply.

    Attributes
    ----------
    timeout
        Seconds a reply is waited for (0: the transport does not time out, as in memory).
    queries
        Queries sent so far (a batch to a process serving several subsystems counts one).
    """

    timeout: float = 0.0
    queries: int = 0

    def exchange(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        """Send ``requests[name]`` to each named subsystem at once and return every reply by name.

        Raises
        ------
        SubsystemUnavailable
            Naming the subsystems that did not reply.
        TransportError
            When the bus itself failed.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement exchange()")

    def send(self, phase: Phase, requests: Mapping[str, bytes]) -> Any:
        """Send the requests and return at once: a handle for :meth:`collect`, which waits for the replies.

        ``collect(send(phase, requests))`` is ``exchange(phase, requests)``; in between the caller may do
        work of its own while the subsystems do theirs. By default nothing goes out before the collect.
        """
        return phase, dict(requests)

    def collect(self, handle: Any) -> dict[str, bytes]:
        """Wait for every reply to the requests behind ``handle``; raises as :meth:`exchange` does."""
        phase, requests = handle
        return self.exchange(phase, requests)

    def connected(self) -> bool:
        """Whether the bus reaches anything now (a lost router is told apart from a dead subsystem)."""
        return True

    def alive(self, name: str) -> bool:
        """Whether subsystem ``name`` is known to be up (its liveliness, on a bus)."""
        return True

    def responsive(self, timeout: float = 0.5) -> bool:
        """Whether the bus answers within ``timeout`` seconds (a hung router does not)."""
        return True

    def trust_last(self, name: str) -> None:
        """The process that last answered as subsystem ``name`` (a replacement, just restored) is it from now
        on: a transport that can tell processes apart ignores the others' replies (by default there is
        nothing to tell apart)."""

    def use_batches(self, owner: Mapping[str, str]) -> None:
        """``{subsystem: the first subsystem of its process}``: send their step and top requests in one query
        where the transport can (by default it sends each alone)."""

    @property
    def batches(self) -> dict[str, list[str]]:
        """The subsystems whose requests go in one query, by the process's first subsystem."""
        return {}

    def close(self) -> None:
        """Release what the transport holds. Safe to call twice."""

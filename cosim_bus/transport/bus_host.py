"""The supplier's side of the bus: :class:`ServiceHost` puts a service (a request handler) on it, with
queryables for describe, step and top, a liveliness token and a publication of every step reply;
:class:`BatchHost` takes the step and top requests of the subsystems one process serves in one query."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from ..protocol import keys
from ..protocol.batch import handle_batch
from .base import Service

__all__ = ["ServiceHost", "BatchHost"]


class ServiceHost:
    """Serve one subsystem on the bus until stopped.

    Use as a context manager; :meth:`wait` blocks until a stop message for the run arrives, or
    :meth:`stop` is called (e.g. from a signal handler).
    """

    def __init__(self, session: zenoh.Session, service: Service, run_id: str,
                 publish: bool = True) -> None:
        self.session = session
        self.service = service
        self.run_id = run_id
        self.publish = publish
        self._lock = threading.Lock()  # one request at a time: the subsystem has one state
        self._stopped = threading.Event()
        self._entities: list[Any] = []
        self._publisher: Any = None

    def __enter__(self) -> ServiceHost:
        run, name = self.run_id, self.service.name
        for phase in keys.PHASES:
            self._entities.append(self.session.declare_queryable(keys.sub_key(run, name, phase),
                                                                 self._handler(phase)))
        if self.publish:
            self._publisher = self.session.declare_publisher(
                keys.sub_out(run, name), congestion_control=zenoh.CongestionControl.DROP)
            self._entities.append(self._publisher)
        self._entities.append(self.session.declare_subscriber(keys.ctl_stop(run), self._on_stop))
        # the token last: when the coordinator sees it, the queryables are declared
        self._entities.append(self.session.liveliness().declare_token(keys.sub_alive(run, name)))
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except zenoh.ZError:
                pass
        self._entities.clear()

    def _handler(self, phase: str) -> Callable[[zenoh.Query], None]:
        key = keys.sub_key(self.run_id, self.service.name, phase)

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = self.answer(payload, phase)
            query.reply(key, reply)
            query.drop()
            self.publish_reply(phase, reply)

        return on_query

    def answer(self, payload: bytes, phase: str) -> bytes:
        """Answer one request, from this subsystem's own queryable or from a batch (:class:`BatchHost`)."""
        with self._lock:
            return self.service.handle(payload, expect=phase)

    def publish_reply(self, phase: str, reply: bytes) -> None:
        """After a step reply went out: publish it on the subsystem's output key."""
        if phase == "step" and self._publisher is not None:
            self._publisher.put(reply)

    def _on_stop(self, sample: zenoh.Sample) -> None:
        self._stopped.set()

    def stop(self) -> None:
        self._stopped.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until stopped; True if stopped, False on timeout."""
        return self._stopped.wait(timeout)


class BatchHost:
    """The batch queryable of a process that serves several subsystems (``cosim serve --name a --name b``).

    It takes the step or top requests of all of them in one query, under the key of the first, and
    answers each through its :class:`ServiceHost`; declare it before the hosts' liveliness tokens.
    """

    def __init__(self, session: zenoh.Session, hosts: Sequence[ServiceHost], run_id: str) -> None:
        self.session = session
        self.hosts = {h.service.name: h for h in hosts}
        self.key = keys.sub_batch(run_id, hosts[0].service.name)
        self._queryable: Any = None

    def __enter__(self) -> BatchHost:
        self._queryable = self.session.declare_queryable(self.key, self._on_query)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._queryable is not None:
            try:
                self._queryable.undeclare()
            except zenoh.ZError:
                pass
            self._queryable = None

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        answered: list[tuple[str, str, bytes]] = []

        def answer(name: str, request: bytes, phase: str) -> bytes:
            reply = self.hosts[name].answer(request, phase)
            answered.append((name, phase, reply))
            return reply

        query.reply(self.key, handle_batch(payload, answer, self.hosts))
        query.drop()
        for name, phase, reply in answered:
            self.hosts[name].publish_reply(phase, reply)



"""What ``cosim watch`` sees: :class:`RunMonitor` publishes the coordinator's status and its rows as
:class:`~cosim_bus.protocol.RunStatus` and :class:`~cosim_bus.protocol.RunRows` messages (msgpack, best
effort, rows batched); :func:`watch_run` subscribes to them."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import zenoh
from pydantic import ValidationError

from ..errors import ProtocolError
from ..protocol import RunRows, RunStatus, decode, encode, keys
from ..protocol.messages import MAX_POINTS

__all__ = ["RunMonitor", "watch_run", "coordinator_present", "declare_coordinator"]


class _Declared(Protocol):
    """A publisher or liveliness token (what :meth:`RunMonitor.close` undeclares)."""

    def undeclare(self) -> None: ...


class RunMonitor:
    """Publishes the coordinator's status and rows for ``cosim watch`` (best effort, batched)."""

    def __init__(self, session: zenoh.Session, run_id: str, columns: Sequence[str], period: float = 0.2) -> None:
        self.session = session
        self.run_id = run_id
        self.columns = list(columns)
        self.period = period
        self._status = session.declare_publisher(keys.bcc_key(run_id, "status"))
        self._rows = session.declare_publisher(keys.bcc_key(run_id, "row"),
                                               congestion_control=zenoh.CongestionControl.DROP)
        self._token = session.liveliness().declare_token(keys.bcc_key(run_id, "alive"))
        self._pending: list[list[float]] = []
        self._last = 0.0
        self._rows_seen = 0
        self._info: dict[str, Any] = {}

    def status(self, info: Mapping[str, Any]) -> None:
        """Publish a status change (rows not yet sent go first, so a watcher sees them before the end)."""
        self.flush()
        self._info = dict(info)
        self._put_status()

    def _put_status(self) -> None:
        info = {k: v for k, v in self._info.items() if k in RunStatus.model_fields and k != "kind"}
        if isinstance(info.get("final_z"), dict):
            info["final_z"] = {k: v if isinstance(v, float | int) and math.isfinite(v) else None
                               for k, v in info["final_z"].items()}
        if isinstance(info.get("late_max_abs_g"), float) and not math.isfinite(info["late_max_abs_g"]):
            info["late_max_abs_g"] = None
        if isinstance(info.get("message"), str):
            info["message"] = info["message"][:65536]
        try:
            message = RunStatus(**{"run_id": self.run_id, **info})
        except ValidationError:  # best effort: a status the watchers could not read is not sent
            return
        self._status.put(encode(message))

    def row(self, values: Sequence[float], force: bool = False) -> None:
        self._pending.append(list(values))
        self._rows_seen += 1
        now = time.monotonic()
        if force or now - self._last >= self.period:
            self.flush()
            self._last = now
            step = self._rows_seen - 1  # the first row is step 0's, which the "running" status already said
            if self._info.get("status") == "running" and self._info.get("step") != step:
                self._info["step"] = step
                self._put_status()

    def flush(self) -> None:
        if self._pending:
            rows = [[v if math.isfinite(v) else None for v in r] for r in self._pending]
            for i in range(0, len(rows), MAX_POINTS):  # a message holds at most MAX_POINTS rows
                self._rows.put(encode(RunRows(run_id=self.run_id, columns=self.columns, rows=rows[i:i + MAX_POINTS])))
            self._pending = []

    def close(self) -> None:
        self.flush()
        entities: tuple[_Declared, ...] = (self._token, self._rows, self._status)
        for e in entities:
            try:
                e.undeclare()
            except zenoh.ZError:
                pass


def watch_run(session: zenoh.Session, run_id: str, on_status: Callable[[dict[str, Any]], None],
              on_rows: Callable[[dict[str, Any]], None]) -> list[Any]:
    """Subscribe to a run's status and rows; returns the subscribers (undeclare them to stop)."""

    def status_cb(sample: zenoh.Sample) -> None:
        try:
            message = decode(sample.payload.to_bytes())
        except ProtocolError:
            return  # not a status message: dropped
        if isinstance(message, RunStatus):
            on_status(message.model_dump())

    def rows_cb(sample: zenoh.Sample) -> None:
        try:
            message = decode(sample.payload.to_bytes())
        except ProtocolError:
            return  # not rows: dropped
        if isinstance(message, RunRows):
            on_rows(message.model_dump())

    return [session.declare_subscriber(keys.bcc_key(run_id, "status"), status_cb),
            session.declare_subscriber(keys.bcc_key(run_id, "row"), rows_cb)]


def coordinator_present(session: zenoh.Session, run_id: str, timeout: float = 1.0) -> bool:
    """Whether a coordinator of run ``run_id`` is on the bus now (its liveliness token, as :class:`RunMonitor`
    and :func:`declare_coordinator` declare it). What the session may not see counts as absent."""
    try:
        replies = session.liveliness().get(keys.bcc_key(run_id, "alive"), timeout=timeout)
    except zenoh.ZError:
        return False
    return any(reply.ok is not None for reply in replies)


def declare_coordinator(session: zenoh.Session, run_id: str) -> _Declared:
    """The coordinator's liveliness token for run ``run_id``, from before its handshake (undeclare it at the
    end): another coordinator that looks for it refuses to take the run."""
    token: _Declared = session.liveliness().declare_token(keys.bcc_key(run_id, "alive"))
    return token

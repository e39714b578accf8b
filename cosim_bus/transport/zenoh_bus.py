"""The Eclipse Zenoh bus: the only module of cosim-bus that imports ``zenoh``.

* :func:`open_session` opens a session from :class:`BusOptions` (mode, connect, listen, a JSON5 config file,
  multicast scouting off unless asked for) and turns Zenoh's errors into :class:`TransportError`.
* :class:`ServiceHost` puts a service (a request handler) on the bus: queryables for describe, step and top, a
  liveliness token, and a publication of every step reply.
* :class:`ZenohTransport` is the coordinator's side of the transport interface: one querier per subsystem
  and phase; a phase's requests go out at once and every reply is counted (a vanished queryable answers
  with zero replies and no error, so silence is detected, not assumed).
* :class:`RunMonitor` publishes the coordinator's status and rows; :func:`wait_for_subsystems` watches the
  liveliness tokens at start-up, and :func:`alive_subsystems` lists the subsystems alive on every run.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import zenoh

from ..errors import ProtocolError, SubsystemError, SubsystemUnavailable, TransportError
from ..protocol import BatchReply, BatchRequest, ErrorReply, decode, keys, pack
from ..protocol.batch import handle_batch
from .base import Phase, Service, Transport

__all__ = ["BusOptions", "open_session", "ServiceHost", "BatchHost", "ZenohTransport", "RunMonitor",
           "wait_for_subsystems", "alive_subsystems", "linked", "send_stop", "watch_run"]


@dataclass(frozen=True)
class BusOptions:
    """How to join the bus; each field maps onto the Zenoh configuration as in zenoh's own tools."""

    mode: str | None = None  # peer | client | router; None: the config file's or Zenoh's default (peer)
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    multicast: bool = False
    extra: tuple[tuple[str, Any], ...] = field(default=())  # (json5 path, value) pairs
    retry: float = 0.0  # seconds to keep trying when no router answers yet (client mode)

    def describe(self) -> str:
        parts = [f"mode {self.mode or 'peer'}"]
        if self.connect:
            parts.append(f"connect {', '.join(self.connect)}")
        if self.listen:
            parts.append(f"listen {', '.join(self.listen)}")
        if self.config_file:
            parts.append(f"config {self.config_file}")
        return "; ".join(parts)


def zenoh_config(opts: BusOptions) -> zenoh.Config:
    """The Zenoh configuration for ``opts`` (flags override the config file)."""
    try:
        conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
        if opts.mode:
            conf.insert_json5("mode", json.dumps(opts.mode))
        if opts.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
        if opts.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(opts.multicast)))
        # Shared memory gives no gain here and misbehaves under CPU stalls.
        conf.insert_json5("transport/shared_memory/enabled", "false")
        for path, value in opts.extra:
            conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid Zenoh configuration ({opts.describe()}): {exc}") from exc
    return conf


def open_session(opts: BusOptions, report: Callable[[str], None] | None = None) -> zenoh.Session:
    """Open a Zenoh session, or raise :class:`TransportError` saying what to check.

    With ``opts.retry`` > 0 a refused connection is retried with backoff for that many seconds, so a
    service started before its router waits for it.
    """
    deadline = time.monotonic() + opts.retry
    delay, told = 0.2, False
    while True:
        try:
            return zenoh.open(zenoh_config(opts))
        except zenoh.ZError as exc:
            if time.monotonic() + delay >= deadline:
                raise _open_failed(opts, exc) from exc
            if report is not None and not told:
                report(f"no router reachable yet at {', '.join(opts.connect) or '?'}; "
                       f"retrying for up to {opts.retry:g} s")
                told = True
            time.sleep(delay)
            delay = min(2.0, delay * 1.5)


def _open_failed(opts: BusOptions, exc: Exception) -> TransportError:
    hint = ""
    if opts.connect:
        hint = (f" Is a router listening at {', '.join(opts.connect)}? Start one with "
                f"`cosim router --listen {opts.connect[0]}`, or check TLS certificates and credentials.")
    elif opts.listen:
        hint = f" Is {', '.join(opts.listen)} already in use?"
    reason = str(exc).split(" at /")[0].rstrip("!. ")  # drop the Rust source location
    return TransportError(f"cannot open a Zenoh session ({opts.describe()}): {reason}.{hint}")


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


class ZenohTransport(Transport):
    """The coordinator's transport over Zenoh.

    Parameters
    ----------
    session
        An open session.
    run_id
        The run whose keys to use.
    names
        The subsystems of the system.
    timeout
        Seconds to wait for each reply; a subsystem that has not replied by then is unavailable.
    """

    def __init__(self, session: zenoh.Session, run_id: str, names: Iterable[str], timeout: float = 2.0,
                 describe_timeout: float = 30.0, is_router: bool = False) -> None:
        self.session = session
        self.run_id = run_id
        self.timeout = timeout
        self.names = list(names)
        self.is_router = is_router
        self._queriers: dict[tuple[str, str], Any] = {}
        self._batch_queriers: dict[str, Any] = {}  # first subsystem of a process -> querier of its batch key
        self._owner: dict[str, str] = {}
        self.queries = 0  # queries sent (a batch counts one)
        for name in self.names:
            for phase in keys.PHASES:
                self._queriers[(name, phase)] = session.declare_querier(
                    keys.sub_key(run_id, name, phase),
                    target=zenoh.QueryTarget.ALL,
                    consolidation=zenoh.ConsolidationMode.NONE,
                    # creating a model may take a while; a step or a z-query must not
                    timeout=max(timeout, describe_timeout) if phase in ("describe", "restore") else timeout,
                )
        # who is alive, from the liveliness tokens, for telling a dead subsystem from a lost router
        self._alive: set[str] = set()
        self._lock = threading.Lock()
        self._watch = session.liveliness().declare_subscriber(keys.sub_alive_all(run_id), self._on_token,
                                                              history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = keys.name_from_alive(str(sample.key_expr))
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
            else:
                self._alive.discard(name)

    def alive(self, name: str) -> bool:
        """Whether subsystem ``name``'s liveliness token is present."""
        with self._lock:
            return name in self._alive

    def connected(self) -> bool:
        """Whether this session reaches a router (always, when it is the router itself)."""
        return self.is_router or linked(self.session)

    def responsive(self, timeout: float = 0.5) -> bool:
        """Whether the router answers now: a liveliness query of the run's tokens completes before
        ``timeout`` (always, when this session is the router). A hung router never completes it: the query
        then ends at its timeout, although the tokens this session already knows are replied locally."""
        if self.is_router:
            return True
        t0 = time.monotonic()
        try:
            list(self.session.liveliness().get(keys.sub_alive_all(self.run_id), timeout=timeout))
        except zenoh.ZError:
            return False
        return time.monotonic() - t0 < 0.8 * timeout

    def exchange(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        return self.collect(self.send(phase, requests))

    def use_batches(self, owner: Mapping[str, str]) -> None:
        """Send the step and top requests of subsystems served by one process in one query to its batch
        queryable: ``owner[name]`` is the first subsystem of the process serving ``name``."""
        for first in set(owner.values()) - set(self._batch_queriers):
            self._batch_queriers[first] = self.session.declare_querier(
                keys.sub_batch(self.run_id, first), target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE, timeout=self.timeout)
        self._owner = dict(owner)

    @property
    def batches(self) -> dict[str, list[str]]:
        """The subsystems whose step and top requests go in one query, by the first of each process."""
        groups: dict[str, list[str]] = {}
        for name, first in self._owner.items():
            groups.setdefault(first, []).append(name)
        return groups

    def send(self, phase: Phase, requests: Mapping[str, bytes]) -> tuple[Phase, dict[Any, Any]]:
        """Send every request of a phase at once; the replies are read by :meth:`collect`.

        Requests to two or more subsystems of one process (see :meth:`use_batches`) go as one batch query.
        """
        singles: dict[str, bytes] = dict(requests)
        batches: dict[str, dict[str, bytes]] = {}
        if self._owner and phase in keys.BATCHED:
            for name in list(singles):
                first = self._owner.get(name)
                if first is not None:
                    batches.setdefault(first, {})[name] = singles.pop(name)
            for first, members in list(batches.items()):
                if len(members) == 1:
                    singles.update(batches.pop(first))
        try:
            pending: dict[Any, Any] = {name: self._queriers[(name, phase)].get(payload=data)
                                       for name, data in singles.items()}
            for first, members in batches.items():
                envelope = pack(BatchRequest, run_id=self.run_id, phase=phase, requests=members)
                pending[tuple(members)] = self._batch_queriers[first].get(payload=envelope)
        except KeyError as exc:
            raise SubsystemUnavailable(f"subsystem {exc.args[0][0]} is not part of this run",
                                       subsystem=str(exc.args[0][0])) from None
        except zenoh.ZError as exc:
            raise TransportError(f"the {phase} request could not be sent: {exc}") from exc
        self.queries += len(pending)
        return phase, pending

    def collect(self, handle: tuple[Phase, dict[Any, Any]]) -> dict[str, bytes]:
        """Wait for the replies to what :meth:`send` sent, counting them: silence is an error, not assumed."""
        phase, pending = handle
        out: dict[str, bytes] = {}
        missing: dict[str, str] = {}
        for who, handler in pending.items():
            oks: list[bytes] = []
            errors: list[str] = []
            for reply in handler:
                if reply.ok is not None:
                    oks.append(reply.ok.payload.to_bytes())
                elif reply.err is not None:
                    errors.append(reply.err.payload.to_string())
            names = list(who) if isinstance(who, tuple) else [who]
            if len(oks) == 1:
                if isinstance(who, tuple):
                    got = self._unbatch(oks[0], names)
                    out.update(got)
                    missing.update({n: "no_reply" for n in names if n not in got})
                else:
                    out[who] = oks[0]
            elif len(oks) > 1:
                raise SubsystemError(f"{len(oks)} services answer as subsystem {names[0]} in run {self.run_id}: "
                                     "stop the extra ones or give them another --name/--run",
                                     subsystem=names[0], code="duplicate")
            else:
                # a silent queryable gives one "Timeout" error at the deadline; no queryable, no reply at all
                why = "timeout" if any("Timeout" in e for e in errors) else "no_reply"
                missing.update({n: why for n in names})
        if missing:
            text = "; ".join(f"subsystem {n}: " + (f"no reply within {self.timeout:g} s" if why == "timeout"
                                                   else "no reply") for n, why in missing.items())
            raise SubsystemUnavailable(f"{phase} request unanswered: {text}", subsystem=next(iter(missing)),
                                       code=next(iter(missing.values())), missing=missing, replies=out)
        return out

    def _unbatch(self, data: bytes, names: Sequence[str]) -> dict[str, bytes]:
        """The replies in a :class:`BatchReply` (an error reply is the error of every subsystem in it)."""
        try:
            msg = decode(data)
        except ProtocolError as exc:
            raise SubsystemError(f"the process serving {', '.join(names)} sent an unreadable batch reply: {exc}",
                                 subsystem=names[0], code="malformed") from exc
        if isinstance(msg, ErrorReply):
            raise SubsystemError(f"the process serving {', '.join(names)} refused a batch: {msg.message}",
                                 subsystem=names[0], code=msg.code)
        if not isinstance(msg, BatchReply):
            raise SubsystemError(f"the process serving {', '.join(names)} answered a batch with a {msg.kind!r} "
                                 "message", subsystem=names[0], code="wrong_kind")
        return {n: msg.replies[n] for n in names if n in msg.replies}

    def close(self) -> None:
        for q in [*self._queriers.values(), *self._batch_queriers.values(), self._watch]:
            try:
                q.undeclare()
            except zenoh.ZError:
                pass
        self._queriers.clear()
        self._batch_queriers.clear()


def linked(session: zenoh.Session) -> bool:
    """Whether the session is connected to at least one router or peer."""
    try:
        return bool(list(session.info.routers_zid()) or list(session.info.peers_zid()))
    except zenoh.ZError:
        return False


def wait_for_subsystems(session: zenoh.Session, run_id: str, names: Sequence[str], timeout: float,
                        report: Callable[[str], None] | None = None,
                        abort: Callable[[], str | None] | None = None,
                        endpoints: Sequence[str] = ()) -> set[str]:
    """Wait until every subsystem's liveliness token is seen, or ``timeout`` seconds pass.

    Returns the names found; ``report`` receives a line for each subsystem as it appears, and one line
    every 2 s naming those still missing, which also says so when the session reaches nothing at
    ``endpoints`` (the locators it was told to connect to). ``abort`` is polled; a message from it ends the
    wait with :class:`SubsystemUnavailable` (e.g. a child process that died).
    """
    wanted = set(names)
    found: set[str] = set()
    lock = threading.Lock()
    all_found = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        name = keys.name_from_alive(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT and name in wanted:
            with lock:
                new = name not in found
                found.add(name)
                done = found >= wanted
            if new and report:
                report(f"  found subsystem {name}")
            if done:
                all_found.set()

    sub = session.liveliness().declare_subscriber(keys.sub_alive_all(run_id), on_sample, history=True)
    try:
        deadline = time.monotonic() + timeout
        next_report = time.monotonic() + 2.0
        while not all_found.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            if all_found.wait(min(0.25, left)):
                break
            if abort is not None:
                why = abort()
                if why:
                    raise SubsystemUnavailable(why, subsystem="")
            with lock:
                missing = sorted(wanted - found)
            if report and missing and time.monotonic() >= next_report:
                next_report += 2.0
                alone = bool(endpoints) and not linked(session)
                report(f"  waiting for {', '.join(missing)} on run {run_id} ..."
                       + (f" (nothing reachable at {', '.join(endpoints)} yet)" if alone else ""))
    finally:
        sub.undeclare()
    with lock:
        return set(found)


#: The liveliness tokens of every subsystem of every run (``keys.sub_alive_all`` takes one run only).
_ALIVE_EVERY_RUN = f"{keys.ROOT}/*/sub/*/alive"


def alive_subsystems(session: zenoh.Session, timeout: float = 1.0, runs: Sequence[str] = ()) -> set[tuple[str, str]]:
    """The (run id, subsystem name) pairs whose liveliness tokens the session sees now, on every run.

    One liveliness query over all runs, and one per run of ``runs`` (access-control rules may allow a run's
    own tokens where they deny the wildcard over all runs), each ending by ``timeout`` seconds at most. What
    the session may not see, or cannot reach, is simply absent.
    """
    handlers = []
    for selector in (_ALIVE_EVERY_RUN, *(keys.sub_alive_all(run) for run in runs)):
        try:
            handlers.append(session.liveliness().get(selector, timeout=timeout))
        except zenoh.ZError:
            continue
    seen: set[tuple[str, str]] = set()
    for handler in handlers:
        for reply in handler:
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr)
            name = keys.name_from_alive(key)
            if name and key.startswith(f"{keys.ROOT}/"):
                seen.add((key.split("/")[1], name))
    return seen


def send_stop(session: zenoh.Session, run_id: str) -> None:
    """Tell every service of the run to stop."""
    session.put(keys.ctl_stop(run_id), b"stop", congestion_control=zenoh.CongestionControl.BLOCK)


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
        self._status.put(json.dumps(self._info, default=str))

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
                self._status.put(json.dumps(self._info, default=str))

    def flush(self) -> None:
        if self._pending:
            rows = [[v if math.isfinite(v) else None for v in r] for r in self._pending]
            self._rows.put(json.dumps({"columns": self.columns, "rows": rows}))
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
            on_status(json.loads(sample.payload.to_bytes()))
        except ValueError:
            pass

    def rows_cb(sample: zenoh.Sample) -> None:
        try:
            on_rows(json.loads(sample.payload.to_bytes()))
        except ValueError:
            pass

    return [session.declare_subscriber(keys.bcc_key(run_id, "status"), status_cb),
            session.declare_subscriber(keys.bcc_key(run_id, "row"), rows_cb)]

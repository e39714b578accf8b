"""The coordinator's side of the bus: :class:`ZenohTransport` (one querier per subsystem and phase; a phase's
requests go out at once and every reply is counted, since a vanished queryable answers with zero replies
and no error), and the start-up helpers: :func:`wait_for_subsystems`, :func:`alive_subsystems`,
:func:`send_stop`."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import zenoh

from ..errors import ProtocolError, SubsystemError, SubsystemUnavailable, TransportError
from ..protocol import BatchReply, BatchRequest, ErrorReply, decode, keys, pack
from .base import Phase, Transport
from .bus_session import linked

log = logging.getLogger(__name__)

__all__ = ["ZenohTransport", "wait_for_subsystems", "alive_subsystems", "send_stop"]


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
        self._source: dict[str, str] = {}  # the process (session id) that last answered as each subsystem
        self._replaced: dict[str, set[str]] = {}  # processes replaced in this run, by subsystem
        self._seen: dict[str, set[str]] = {}  # every process that answered as each subsystem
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
            names = list(who) if isinstance(who, tuple) else [who]
            replaced = self._replaced.get(names[0], set())
            for reply in handler:
                if reply.ok is not None:
                    source = str(reply.replier_id.zid) if reply.replier_id is not None else ""  # its session
                    if source and source in replaced:  # a process replaced in this run: never heard again
                        log.warning("ignored a %s reply of subsystem %s from its replaced process %s", phase,
                                    names[0], source)
                        continue
                    oks.append(reply.ok.payload.to_bytes())
                    self._source[names[0]] = source
                    self._seen.setdefault(names[0], set()).add(source)
                elif reply.err is not None:
                    errors.append(reply.err.payload.to_string())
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

    def trust_last(self, name: str) -> None:
        """The process that last answered as subsystem ``name`` (its replacement, just described and restored)
        is it from now on: every other process that answered as it in this run is ignored (a hung process that
        wakes up after its replacement took over)."""
        source = self._source.get(name)
        if source:
            self._replaced.setdefault(name, set()).update(self._seen.get(name, set()) - {source})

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


#: The liveliness tokens of every subsystem of every run (``keys.sub_alive_all`` takes one run only).
_ALIVE_EVERY_RUN = f"{keys.ROOT}/*/sub/*/alive"


def wait_for_subsystems(session: zenoh.Session, run_id: str, names: Sequence[str], timeout: float,
                        report: Callable[[str], None] | None = None,
                        abort: Callable[[], str | None] | None = None,
                        endpoints: Sequence[str] = (), elsewhere: set[tuple[str, str]] | None = None) -> set[str]:
    """Wait until every subsystem's liveliness token is seen, or ``timeout`` seconds pass.

    Returns the names found; ``report`` receives a line for each subsystem as it appears, and one line
    every 2 s naming those still missing, which also says so when the session reaches nothing at
    ``endpoints`` (the locators it was told to connect to). ``abort`` is polled; a message from it ends the
    wait with :class:`SubsystemUnavailable` (e.g. a child process that died). ``elsewhere``, when given,
    collects the (run id, name) of every subsystem alive on the bus during the wait, on any run: what a
    message about those not found can point to.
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
    watch = AliveEverywhere(session, elsewhere) if elsewhere is not None else None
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
        if watch is not None:
            watch.close()
    with lock:
        return set(found)


class AliveEverywhere:
    """Every subsystem alive on the bus, on any run, while it is open: a liveliness subscriber over all runs
    (with history), adding each token that appears to ``pairs`` as (run id, name) and removing each that goes.

    What a message about a subsystem not found can point to: it sees what came and went during a wait, where a
    survey afterwards (:func:`alive_subsystems`) can come back empty from a loaded router. Access control may
    deny the wildcard; then it sees nothing and the survey's per-run queries remain.
    """

    def __init__(self, session: zenoh.Session, pairs: set[tuple[str, str]] | None = None) -> None:
        self.pairs: set[tuple[str, str]] = set() if pairs is None else pairs
        self._lock = threading.Lock()
        try:
            self._sub: Any = session.liveliness().declare_subscriber(_ALIVE_EVERY_RUN, self._on_token, history=True)
        except zenoh.ZError:
            self._sub = None

    def _on_token(self, sample: zenoh.Sample) -> None:
        pair = _run_and_name(str(sample.key_expr))
        if pair is not None:
            with self._lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self.pairs.add(pair)
                else:
                    self.pairs.discard(pair)

    def seen(self) -> set[tuple[str, str]]:
        """A copy of the pairs alive now."""
        with self._lock:
            return set(self.pairs)

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None


def _run_and_name(key: str) -> tuple[str, str] | None:
    """(run id, subsystem name) of a liveliness token's key, None for another key."""
    name = keys.name_from_alive(key)
    return (key.split("/")[1], name) if name and key.startswith(f"{keys.ROOT}/") else None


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
            pair = _run_and_name(str(reply.ok.key_expr)) if reply.ok is not None else None
            if pair is not None:
                seen.add(pair)
    return seen


def send_stop(session: zenoh.Session, run_id: str) -> None:
    """Tell every service of the run to stop."""
    session.put(keys.ctl_stop(run_id), b"stop", congestion_control=zenoh.CongestionControl.BLOCK)



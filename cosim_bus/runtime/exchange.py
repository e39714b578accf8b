"""The coordinator's messages to its subsystems: fan-out, replies, and riding out faults of the bus.

:class:`Exchange` sends a round of requests to named subsystems over a transport and returns their decoded
replies. It counts the round trips, classifies silence (a hung subsystem, a killed one, a lost router),
retries where a retry can help, and brings back a lost subsystem that keeps checkpoints (``resume``). The
coordinator loop and the handshake go through it; nothing else talks to the transport.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ProtocolError, SubsystemError, SubsystemUnavailable, TransportError
from ..protocol import DescribeReply, DescribeRequest, ErrorReply, RestoreRequest, decode, encode
from ..transport.base import Phase, Transport

__all__ = ["FaultPolicy", "Exchange"]

#: what :meth:`Exchange.read_reply` returns for a reply from a process not set up for the run (a replacement)
_FRESH: Any = object()

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FaultPolicy:
    """How the coordinator rides out faults of the bus.

    Parameters
    ----------
    reconnect
        Seconds to wait for a lost router to come back before the run fails.
    retries
        Times an unanswered request is sent again while its subsystem still looks alive.
    backoff
        First pause between attempts, in seconds; it doubles with every attempt.
    grace
        Seconds to wait, when a subsystem's token vanished, for the session to notice a lost router.
    resume
        Seconds to wait for a lost subsystem that keeps checkpoints to come back (0: fail at once).
    """

    reconnect: float = 10.0
    retries: int = 4
    backoff: float = 0.05
    grace: float = 0.5  # before a vanished token counts as a dead subsystem, time to notice a lost router
    resume: float = 30.0  # seconds to wait for a lost subsystem that keeps checkpoints (0: do not resume)


class Exchange:
    """Rounds of requests to the subsystems of one run, over ``transport``.

    Parameters
    ----------
    transport
        Reaches the subsystems.
    run_id
        The run every reply must belong to.
    faults
        How long to wait for a lost router or subsystem, and how often to retry.
    report
        Receives one line per event a user should see (a lost router, a subsystem brought back).
    restart
        Called with a subsystem's name to start its process again (by whoever started it), or None.
    """

    def __init__(self, transport: Transport, run_id: str, faults: FaultPolicy | None = None,
                 report: Callable[[str], None] | None = None, restart: Callable[[str], None] | None = None) -> None:
        self.transport = transport
        self.run_id = run_id
        self.faults = faults or FaultPolicy()
        self.report = report or (lambda line: None)
        self.restart = restart
        self.round_trips = 0
        self.interruptions: list[dict[str, Any]] = []
        #: What resuming a subsystem needs: its description and its parameters (set at the handshake).
        self.descriptions: dict[str, DescribeReply] = {}
        self.parameters: dict[str, dict[str, Any]] = {}
        self._resumed: set[tuple[str, int]] = set()  # (subsystem, state) brought back once already

    def send(self, phase: Phase, requests: Mapping[str, bytes]) -> Any:
        """Send a round at once and return the transport's handle for :meth:`__call__`."""
        return self.transport.send(phase, requests)

    def raw(self, phase: Phase, requests: Mapping[str, bytes]) -> dict[str, bytes]:
        """One plain round trip (the handshake's): reply bytes by name, counted, no retries."""
        raw = self.transport.exchange(phase, requests)
        self.round_trips += 1
        return raw

    @property
    def queries(self) -> int:
        """Bus queries sent (a batch to a process serving several subsystems counts one)."""
        return self.transport.queries

    @property
    def batches(self) -> dict[str, list[str]]:
        return dict(self.transport.batches)

    def use_batches(self, batches: Mapping[str, str]) -> None:
        """Tell the transport which subsystems one process serves, if it can batch their requests."""
        if batches:
            self.transport.use_batches(batches)

    def __call__(self, phase: Phase, requests: Mapping[str, Any], step: int | None, sent: Any = None
                 ) -> dict[str, Any]:
        """Send messages (or their bytes) to subsystems in parallel and return every reply, decoded.

        ``sent`` is the handle of :meth:`send` when the requests went out already.

        Error replies become :class:`SubsystemError`. A reply for another run or step is discarded with a
        warning and the request sent again (a service answers a repeated step from its cache, so it never
        steps twice). Silence is classified: a timeout means hung; no reply while the subsystem's liveliness
        token is gone means killed or disconnected; no reply while the router is lost means waiting for the
        router (up to ``faults.reconnect`` seconds). Anything else is retried with backoff.
        """
        pending = dict(requests)
        replies: dict[str, Any] = {}
        attempt, outage = 0, None
        policy = self.faults
        while True:
            t_sent = time.monotonic()
            try:
                if sent is not None:  # the first attempt went out already; any retry is sent anew
                    handle, sent = sent, None
                    raw = self.transport.collect(handle)
                else:
                    raw = self.transport.exchange(phase, {n: m if isinstance(m, bytes) else encode(m)
                                                          for n, m in pending.items()})
                silent: dict[str, str] = {}
            except SubsystemUnavailable as exc:
                if not exc.missing:
                    raise
                raw, silent = exc.replies, dict(exc.missing)
            self.round_trips += 1
            for name, data in raw.items():
                msg = self.read_reply(name, data, phase, step)
                if msg is _FRESH:
                    silent[name] = "fresh"
                elif msg is None:
                    silent[name] = "stale"
                else:
                    replies[name] = msg
                    pending.pop(name)
            if not pending:
                if outage is not None:
                    self._note_interruption(step, phase, "router", time.monotonic() - outage)
                return replies
            fresh = [n for n, why in silent.items() if why == "fresh"]
            if fresh:  # a new process answers as the subsystem (a replacement): set it up, then ask again
                if all(self._resume(n, phase, step, fresh=True) for n in fresh):
                    attempt = 0
                    continue
                raise SubsystemError(f"subsystem {fresh[0]} answered the {phase} request of step {step} from a "
                                     "process that was never set up for this run (a replacement?), and it could "
                                     "not be restored there", subsystem=fresh[0], step=step, code="not_described")
            hung = [n for n, why in silent.items() if why == "timeout"]
            if hung and not self._responsive():
                # the router itself answers nothing: it (or the network) is hung, not the subsystems
                now = time.monotonic()
                if outage is None:
                    outage = now
                    self.report(f"  no reply to the {phase} request of step {step} within {self._timeout():g} s, "
                                "and the router answers no liveliness query: the router or the network looks "
                                f"hung; waiting up to {policy.reconnect:g} s for it")
                if now - outage > policy.reconnect:
                    silent_s = now - outage + self._timeout()
                    raise TransportError(
                        f"no reply to the {phase} request of step {step} for {silent_s:.1f} s, and the router "
                        "answered no liveliness query either: the router or the network is hung (a stopped "
                        f"router, a link down); it did not recover within --reconnect {policy.reconnect:g} s")
                continue
            if hung:
                # a subsystem that does not answer within its timeout is treated as one that is gone: brought
                # back from its checkpoint where it keeps them (ours: its process ended and started anew)
                if all(self._resume(n, phase, step, hung=True) for n in hung):
                    attempt = 0
                    continue
                none_came = (f"; no replacement answered within --resume-wait {policy.resume:g} s"
                             if self._resumable(hung[0], phase, step) and self.restart is None else "")
                raise SubsystemUnavailable(
                    f"subsystem {hung[0]} did not answer the {phase} request within {self._timeout():g} s: it "
                    f"is hung or overloaded (if its steps are legitimately slow, raise --timeout){none_came}",
                    subsystem=hung[0], step=step, code="timeout")
            if not self._connected():
                now = time.monotonic()
                if outage is None:
                    outage = now
                    self.report(f"  lost the connection to the router at step {step}; waiting up to "
                                f"{policy.reconnect:g} s for it to come back")
                if now - outage > policy.reconnect:
                    raise TransportError(f"lost the connection to the router during the {phase} request of step "
                                         f"{step}, and it did not come back within {policy.reconnect:g} s")
                time.sleep(0.1)
                continue
            attempt += 1
            time.sleep(policy.backoff * 2 ** min(attempt, 6))
            gone = [n for n in pending if not self._alive(n)]
            if gone and (attempt >= 2 or outage is None):
                waited = time.monotonic() - t_sent
                # a lost router takes every token with it, and the session may not know it yet
                time.sleep(policy.grace)
                if not self._connected():
                    continue
                if all(self._resume(n, phase, step) for n in gone):
                    attempt = 0
                    continue
                again = " again, after it was brought back at this step" if (gone[0], step) in self._resumed else ""
                raise SubsystemUnavailable(
                    f"subsystem {gone[0]} is gone{again}: no reply to the {phase} request (after {waited:.2f} s) and "
                    "its liveliness token was lost (process killed, crashed, hung past its lease, or disconnected)",
                    subsystem=gone[0], step=step, code="gone")
            if attempt > policy.retries:
                name = next(iter(pending))
                raise SubsystemUnavailable(f"subsystem {name} did not answer the {phase} request after "
                                           f"{policy.retries + 1} attempts", subsystem=name, step=step)

    def read_reply(self, name: str, data: bytes, phase: str, step: int | None) -> Any:
        """Decode one reply; None (with a warning) for a reply to another run or step."""
        try:
            msg = decode(data)
        except ProtocolError as exc:
            raise SubsystemError(f"subsystem {name} sent an unreadable {phase} reply: {exc}",
                                 subsystem=name, step=step, code="malformed") from exc
        if isinstance(msg, ErrorReply):
            if msg.code == "not_described" and self._resumable(name, phase, step):
                return _FRESH  # a process started anew as this subsystem: the coordinator brings it back
            what = "failed on the" if msg.code == "subsystem_exception" else "refused the"
            raise SubsystemError(f"subsystem {name} {what} {phase} request: {msg.message}",
                                 subsystem=name, step=step, code=msg.code)
        got = msg.step if hasattr(msg, "step") else getattr(msg, "state", None)
        if msg.run_id != self.run_id or (step is not None and got is not None and got != step):
            log.warning("discarded a %s reply of subsystem %s for run %r step %s (expected run %r step %s)",
                        phase, name, msg.run_id, got, self.run_id, step)
            return None
        return msg

    def _resumable(self, name: str, phase: str, step: int | None) -> bool:
        """``name`` keeps checkpoints, the policy resumes, and the request expects a state (a step or top)."""
        desc = self.descriptions.get(name)
        return bool(desc is not None and desc.capabilities.checkpoints and self.faults.resume > 0 and
                    step is not None and phase in ("step", "top"))

    def _resume(self, name: str, phase: str, step: int | None, hung: bool = False, fresh: bool = False) -> bool:
        """Bring back a lost (or, ``hung``, silent) subsystem that keeps checkpoints: wait for it (restart it
        if we started it: a hung process is ended first), describe it again and restore the state the pending
        request expects (``step``: a step request for step k and a z-query at state k both expect state k).
        False if it cannot be."""
        if not self._resumable(name, phase, step):
            return False
        assert step is not None
        state, desc = step, self.descriptions[name]
        if (name, state) in self._resumed:  # restored here once and lost again: it fails at this step
            self.report(f"  subsystem {name} was lost again at step {step} after it was brought back there; "
                        "not resuming it a second time")
            return False
        self._resumed.add((name, state))
        t0 = time.monotonic()
        how = (f"did not answer within {self._timeout():g} s (hung)" if hung else
               "answers from a new process" if fresh else "was lost")
        then = ("ending its process and starting it again" if self.restart is not None else
                f"waiting up to {self.faults.resume:g} s for a replacement to come back")
        self.report(f"  subsystem {name} {how} at step {step}; it keeps checkpoints, so {then}")
        if self.restart is not None:
            self.restart(name)
        while time.monotonic() - t0 < self.faults.resume:
            if not self._alive(name):
                time.sleep(0.05)
                continue
            try:
                again = decode(self.transport.exchange("describe", {name: encode(DescribeRequest(
                    run_id=self.run_id, subsystem=name, parameters=self.parameters.get(name, {})))})[name])
                if not isinstance(again, DescribeReply) or again.inputs != desc.inputs or \
                        again.outputs != desc.outputs:
                    raise SubsystemError(f"subsystem {name} came back with other ports; cannot resume the run",
                                         subsystem=name, step=step, code="changed")
                back = decode(self.transport.exchange("restore", {name: encode(RestoreRequest(
                    run_id=self.run_id, state=state))})[name])
            except SubsystemUnavailable:
                time.sleep(0.1)  # routable a moment after its token appears
                continue
            if isinstance(back, ErrorReply):
                raise SubsystemError(f"subsystem {name} came back but could not restore state {state}: "
                                     f"{back.message}", subsystem=name, step=step, code=back.code)
            self.transport.trust_last(name)  # the process that went silent never answers this run again
            self.round_trips += 2
            self._note_interruption(step, phase, f"subsystem {name}", time.monotonic() - t0)
            return True
        return False

    def _note_interruption(self, step: int | None, phase: str, cause: str, seconds: float) -> None:
        self.interruptions.append({"step": step, "phase": phase, "cause": cause, "seconds": round(seconds, 3)})
        what = "the router is back" if cause == "router" else f"{cause} is back and restored"
        self.report(f"  {what} after {seconds:.2f} s; continuing at step {step}")

    def _connected(self) -> bool:
        return self.transport.connected()

    def _alive(self, name: str) -> bool:
        return self.transport.alive(name)

    def _responsive(self) -> bool:
        return self.transport.responsive()

    def _timeout(self) -> float:
        return float(self.transport.timeout)


"""Malformed messages at a live service: one ``cosim serve`` on a real router, thousands of bad requests.

    test client (one session) ── tcp/127.0.0.1:PORT ── cosim router ── cosim serve paper_a.py:SubsystemA --name A

Every request gets exactly one reply, an ErrorReply (or a regular reply when the mutation happened to be
valid); afterwards the service still describes, steps and answers z-queries with the values an in-process
service gives, and its process is alive.
"""

from __future__ import annotations

import math
import time

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from cosim_bus import PROTOCOL_VERSION
from cosim_bus.protocol import (
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    RestoreRequest,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    WindowSpec,
    decode,
    encode,
    keys,
)
from cosim_bus.protocol.codec import MAX_MESSAGE_BYTES
from cosim_bus.protocol.messages import RestoreReply
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.service import SubsystemService
from cosim_bus.transport.zenoh_bus import BusOptions, open_session, wait_for_subsystems

from ..bus.conftest import ROOT, Processes, free_port, wait_port

RUN = "fuzz"
PHASES = sorted(keys.PHASES)
A = "services/paper_a.py:SubsystemA"
N_MESSAGES = 10_000

# -- what is sent ---------------------------------------------------------------------------------------
_window = WindowSpec(center=[0.5], axes=[[0.25]], tol=1e-8, max_samples=17)
BASES = [msgpack.unpackb(encode(m)) for m in (
    DescribeRequest(run_id=RUN, subsystem="A", parameters={"fct": "atan", "x0": [1.0, 1.0, 1.0]}),
    StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[0.5]),
    StepRequest(run_id=RUN, step=1, t=0.1, dt=0.1, inputs=[0.5], points=[[0.5]], jacobian=True),
    StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[0.5], window=_window),
    TopRequest(run_id=RUN, state=0, points=[[0.5], [0.7]], jacobian=True),
    TopRequest(run_id=RUN, state=1, points=[[0.5]], window=_window),
    RestoreRequest(run_id=RUN, state=0),
)]

# values close to what a field expects, and values far from it
CLOSE = st.sampled_from([
    RUN, "other-run", "", "A", "B", "a/b", 0, 1, 2, -1, 2**63, PROTOCOL_VERSION + 1, 0.1, -0.5, 1e308,
    math.nan, math.inf, -math.inf, True, None, [], [0.5], [0.5, 1.0], [math.nan], [math.inf], [[0.5]],
    [[math.nan]], [[0.5, 1.0]], [[]], [[0.5]] * 5000, {"fct": "tan"}, {"x0": [1.0]}, {"x0": "text"},
    {"integrator": "rk99"}, {"colour": 1}, {"x0": [math.nan, 0.0, 0.0]},
    {"center": [0.5], "axes": [[1.0]] * 9, "tol": 1e-8, "max_samples": 9},
    {"center": [0.5], "axes": [[1.0, 2.0]], "tol": 1e-8, "max_samples": 9},
    {"center": [math.nan], "axes": [[1.0]], "tol": 1e-8, "max_samples": 9},
    {"center": [0.5], "axes": [[1e300]], "tol": 1e-300, "max_samples": 4096},
    "describe", "step", "top", "restore", "stepped", "error",
])
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=6),
                    st.binary(max_size=6))
VALUES = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
    st.text(max_size=5), inner, max_size=3), max_leaves=4)


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """A valid request with one to three fields replaced, removed or added (mostly schema errors)."""
    obj = dict(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        name = draw(st.sampled_from([*sorted(obj), "extra"]))
        if draw(st.integers(0, 4)) == 0:
            obj.pop(name, None)
        else:
            obj[name] = draw(st.one_of(CLOSE, CLOSE, CLOSE, VALUES))
    return msgpack.packb(obj, use_bin_type=True)


# requests that fit the schema but not the service: wrong sizes, non-finite values, other runs and states
NUMBER = st.sampled_from([0.5, -1.0, 0.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf])
VECTOR = st.lists(NUMBER, max_size=3)
RUNS = st.sampled_from([RUN, RUN, "other-run"])
SMALL = st.integers(0, 3)


PROTOCOLS = st.sampled_from([PROTOCOL_VERSION] * 8 + [PROTOCOL_VERSION + 1, 0])


def _request(kind: str, protocol: int, **fields: object) -> tuple[str, bytes]:
    """A request of ``kind``, to be sent on the key that serves it."""
    return kind, msgpack.packb({"kind": kind, "protocol": protocol, **fields}, use_bin_type=True)


WINDOWS = st.one_of(st.none(), st.builds(
    lambda c, a, tol, n: {"center": c, "axes": a, "tol": tol, "max_samples": n},
    VECTOR, st.lists(VECTOR, min_size=1, max_size=3), st.sampled_from([1e-8, 1e-300, 0.5]),
    st.sampled_from([2, 9, 4096])))
SEMANTIC = st.one_of(
    st.builds(lambda v, run, k, t, dt, u, pts, w: _request("step", v, run_id=run, step=k, t=t, dt=dt, inputs=u,
                                                           points=pts, window=w),
              PROTOCOLS, RUNS, SMALL, NUMBER, st.sampled_from([0.1, 1e-300, 1e300, math.inf]), VECTOR,
              st.lists(VECTOR, max_size=3), WINDOWS),
    st.builds(lambda v, run, k, pts, jac, w: _request("top", v, run_id=run, state=k, points=pts, jacobian=jac,
                                                      window=w),
              PROTOCOLS, RUNS, SMALL, st.lists(VECTOR, min_size=1, max_size=3), st.booleans(), WINDOWS),
    st.builds(lambda v, run, name, params: _request("describe", v, run_id=run, subsystem=name, parameters=params),
              PROTOCOLS, RUNS, st.sampled_from(["A", "A", "B"]), st.dictionaries(
                  st.sampled_from(["fct", "x0", "integrator", "colour"]),
                  st.sampled_from(["tan", "atan", "rk4", "rk99", 1.0, [1.0, 2.0, 3.0], [math.nan] * 3, [1.0]]),
                  max_size=2)),
    st.builds(lambda v, run, k: _request("restore", v, run_id=run, state=k), PROTOCOLS, RUNS, SMALL),
)
ANY_KEY = st.sampled_from(PHASES)


@st.composite
def truncated(draw: st.DrawFn) -> bytes:
    data = msgpack.packb(draw(st.sampled_from(BASES)), use_bin_type=True)
    return data[: draw(st.integers(0, len(data) - 1))]


#: (key, payload): most schema-valid requests go to the key that serves them, the rest anywhere
MESSAGES = st.one_of(SEMANTIC, SEMANTIC, SEMANTIC, st.tuples(ANY_KEY, st.one_of(
    SEMANTIC.map(lambda m: m[1]), mutated(), truncated(), st.binary(max_size=64),
    VALUES.map(lambda v: msgpack.packb(v, use_bin_type=True)))))
BATCH = 25  # messages per generated example: hypothesis's per-example cost is shared


# -- the live service -----------------------------------------------------------------------------------
def _one_reply(session: zenoh.Session, phase: str, payload: bytes) -> object:
    replies = list(session.get(keys.sub_key(RUN, "A", phase), payload=payload, timeout=5.0,
                               consolidation=zenoh.ConsolidationMode.NONE))
    assert len(replies) == 1, f"{len(replies)} replies to a {phase} request of {len(payload)} bytes"
    assert replies[0].ok is not None, replies[0].err.payload.to_string()
    reply = decode(replies[0].ok.payload.to_bytes())  # raises if the service sent something undecodable
    assert isinstance(reply, DescribeReply | StepReply | TopReply | RestoreReply | ErrorReply), reply
    if isinstance(reply, ErrorReply):
        assert reply.code and reply.message and reply.subsystem == "A"
    return reply


@pytest.fixture
def service(procs: Processes):
    port = free_port()
    locator = f"tcp/127.0.0.1:{port}"
    procs.start(["router", "--listen", locator], "router")
    wait_port(port)
    proc = procs.start(["serve", A, "--name", "A", "--run", RUN, "--mode", "client", "--connect", locator], "A")
    with open_session(BusOptions(mode="client", connect=(locator,))) as session:
        assert wait_for_subsystems(session, RUN, ["A"], 20) == {"A"}
        yield session, proc


def test_ten_thousand_malformed_messages_then_a_normal_run(service):
    session, proc = service
    sent: list[int] = []
    codes: dict[str, int] = {}

    @settings(max_examples=N_MESSAGES // BATCH, deadline=None, database=None, derandomize=True,
              phases=[Phase.generate], suppress_health_check=list(HealthCheck))
    @given(st.lists(MESSAGES, min_size=BATCH, max_size=BATCH))
    def batch(messages: list[tuple[str, bytes]]) -> None:
        for phase, payload in messages:
            reply = _one_reply(session, phase, payload)
            sent.append(len(payload))
            if isinstance(reply, ErrorReply):
                codes[reply.code] = codes.get(reply.code, 0) + 1

    t0 = time.perf_counter()
    batch()
    elapsed = time.perf_counter() - t0
    assert len(sent) >= N_MESSAGES
    # the refusals cover the kinds of bad input the issue names
    for code in ("malformed", "schema", "unknown_kind", "wrong_kind", "wrong_run", "bad_size", "non_finite",
                 "protocol", "bad_parameters"):
        assert codes.get(code, 0) > 0, (code, codes)
    print(f"{len(sent)} malformed messages in {elapsed:.1f} s ({1e3 * elapsed / len(sent):.2f} ms each): {codes}")

    # too large for the codec: refused before unpacking, and the service still answers
    huge = _one_reply(session, "step", b"\x00" * (MAX_MESSAGE_BYTES + 1))
    assert isinstance(huge, ErrorReply) and huge.code == "too_large"

    # a normal describe, step and z-query, answered as an in-process service answers them
    local = SubsystemService(load_class(A, ROOT), "A")
    requests = [("describe", DescribeRequest(run_id=RUN, subsystem="A", parameters={"fct": "tan"})),
                ("step", StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[0.3], points=[[0.3]],
                                     jacobian=True)),
                ("top", TopRequest(run_id=RUN, state=1, points=[[0.1], [0.2]], window=_window)),
                ("step", StepRequest(run_id=RUN, step=1, t=0.1, dt=0.1, inputs=[0.2]))]
    for phase, request in requests:
        got = _one_reply(session, phase, encode(request))
        assert not isinstance(got, ErrorReply), got
        want = decode(local.handle(encode(request), expect=phase))
        assert got == want.model_copy(update={"software": got.software}) if isinstance(got, DescribeReply) \
            else got == want
    assert proc.poll() is None, "the service process died"

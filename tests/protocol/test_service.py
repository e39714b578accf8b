"""The subsystem service: request bytes in, reply bytes out, never an exception.

A small counting subsystem (x' = -a x + b u, y = x, q = 1) shows what the service does to the supplier's
object: how often ``step`` ran, and with which inputs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim_bus import PROTOCOL_VERSION, Description, Subsystem
from cosim_bus.numerics.chebyshev import evaluate
from cosim_bus.protocol import (
    BatchReply,
    BatchRequest,
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    WindowSpec,
    decode,
    encode,
)
from cosim_bus.runtime.service import SubsystemService, handle_batch

RUN = "run-1"


class Counting(Subsystem):
    """x' = -a x + b u (explicit Euler), y = x of relative order 1; records every step call."""

    def __init__(self, x0: float = 1.0, a: float = 1.0, b: float = 2.0, fail_above: float = math.inf) -> None:
        if a < 0:
            raise ValueError("a must be >= 0")
        self.x, self.a, self.b, self.fail_above = float(x0), float(a), float(b), float(fail_above)
        self.calls: list[tuple[float, float, dict[str, float]]] = []

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 1})

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        if abs(u["u"]) > self.fail_above:
            raise RuntimeError(f"u = {u['u']} is out of range")
        self.calls.append((t, dt, dict(u)))
        self.x += dt * (-self.a * self.x + self.b * u["u"])

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [self.x]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"y": -self.a * self.x + self.b * u["u"]}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"y": {"u": self.b}}


class WrongCount(Counting):
    """Breaks rule 4: two values for an output of order 1."""

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [self.x, 0.0]}


def _service(cls: type[Subsystem] = Counting, **parameters) -> SubsystemService:
    service = SubsystemService(cls, "A")
    reply = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters=parameters))))
    assert isinstance(reply, DescribeReply), reply
    return service


def _step(k: int, u: float = 0.5, **kw) -> bytes:
    fields = {"run_id": RUN, "step": k, "t": 0.1 * k, "dt": 0.1, "inputs": [u]}
    fields.update(kw)
    return encode(StepRequest(**fields))


def _error(data: bytes) -> ErrorReply:
    reply = decode(data)
    assert isinstance(reply, ErrorReply), reply
    return reply


# -- the normal exchange ------------------------------------------------------------------------------
def test_describe_step_top():
    service = SubsystemService(Counting, "A")
    reply = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A",
                                                         parameters={"x0": 3.0})), expect="describe"))
    assert isinstance(reply, DescribeReply)
    assert [(o.name, o.order) for o in reply.outputs] == [("y", 1)]
    assert [p.name for p in reply.inputs] == ["u"]
    assert reply.capabilities.jacobian is True
    assert reply.initial == [[3.0]]

    stepped = decode(service.handle(_step(0, 1.0, points=[[1.0], [3.0]], jacobian=True), expect="step"))
    assert isinstance(stepped, StepReply) and stepped.step == 0 and stepped.subsystem == "A"
    x1 = 3.0 + 0.1 * (-3.0 + 2.0 * 1.0)  # explicit Euler of x' = -x + 2u from x0 = 3 with u = 1
    assert stepped.derivatives == [[x1]]
    assert stepped.top == [[-x1 + 2.0], [-x1 + 6.0]]
    assert stepped.jacobian == [[[2.0]], [[2.0]]]

    top = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[0.0]])), expect="top"))
    assert isinstance(top, TopReply) and top.state == 1 and top.top == [[-x1]] and top.jacobian == []


# -- the rules ----------------------------------------------------------------------------------------
def test_step_out_of_order():
    service = _service()
    err = _error(service.handle(_step(1)))
    assert err.code == "out_of_order" and err.step == 1 and err.subsystem == "A" and err.run_id == RUN
    assert "expected step 0" in err.message
    assert service._sub.calls == []
    decode(service.handle(_step(0)))
    assert _error(service.handle(_step(2))).code == "out_of_order"


def test_repeated_step_is_answered_from_cache_without_stepping_twice():
    service = _service()
    sub = service._sub
    first = service.handle(_step(0, 1.0))
    x_after = sub.x
    again = service.handle(_step(0, 1.0))
    assert again == first  # the identical bytes
    assert len(sub.calls) == 1 and sub.x == x_after
    # the state did not advance: a z-query at state 1 is served, one at state 2 is not, derivatives unchanged
    top = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[0.0]]))))
    assert isinstance(top, TopReply) and top.top == [[-x_after]]
    beyond = encode(TopRequest(run_id=RUN, state=2, points=[[0.0]]))
    assert _error(service.handle(beyond)).code == "wrong_state"
    assert decode(again).derivatives == [[x_after]]
    # and the next step is step 1
    assert decode(service.handle(_step(1))).step == 1 and len(sub.calls) == 2


def test_wrong_run_id():
    service = _service()
    for request in (_step(0, run_id="other"), encode(TopRequest(run_id="other", state=0, points=[[0.0]]))):
        err = _error(service.handle(request))
        assert err.code == "wrong_run" and err.run_id == "other"
        assert RUN in err.message
    assert service._sub.calls == []


def test_no_run_set_up():
    err = _error(SubsystemService(Counting, "A").handle(_step(0)))
    assert err.code == "not_described"


@pytest.mark.parametrize(
    "request_bytes",
    [
        _step(0, inputs=[]),
        _step(0, inputs=[1.0, 2.0]),
        _step(0, points=[[1.0, 2.0]]),
        encode(TopRequest(run_id=RUN, state=0, points=[[1.0], []])),
    ],
    ids=["no inputs", "two inputs", "point of two", "empty point"],
)
def test_wrong_vector_size(request_bytes):
    service = _service()
    err = _error(service.handle(request_bytes))
    assert err.code == "bad_size"
    assert "1 inputs (u)" in err.message
    assert service._sub.calls == []


@pytest.mark.parametrize(
    "request_bytes",
    [
        _step(0, inputs=[math.nan]),
        _step(0, inputs=[math.inf]),
        _step(0, points=[[-math.inf]]),
        _step(0, t=math.nan),
        _step(0, dt=math.inf),
        encode(TopRequest(run_id=RUN, state=0, points=[[math.nan]])),
    ],
    ids=["nan input", "inf input", "inf point", "nan t", "inf dt", "nan z-query"],
)
def test_non_finite_input(request_bytes):
    service = _service()
    err = _error(service.handle(request_bytes))
    assert err.code == "non_finite"
    assert service._sub.calls == []
    # nothing happened: step 0 is still the next one
    assert isinstance(decode(service.handle(_step(0))), StepReply)


def test_unknown_or_bad_parameter():
    service = SubsystemService(Counting, "A")
    err = _error(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"colour": 1}))))
    assert err.code == "bad_parameters"
    assert "'colour'" in err.message and "x0" in err.message  # says what is accepted
    err = _error(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"a": -1.0}))))
    assert err.code == "bad_parameters" and "a must be >= 0" in err.message
    err = _error(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"x0": [1]}))))
    assert err.code == "bad_parameters"


def test_wrong_subsystem_name():
    err = _error(SubsystemService(Counting, "A").handle(encode(DescribeRequest(run_id=RUN, subsystem="B"))))
    assert err.code == "wrong_subsystem"


@pytest.mark.parametrize(
    "request_bytes",
    [
        encode(DescribeRequest(protocol=PROTOCOL_VERSION + 1, run_id=RUN, subsystem="A")),
        _step(0, protocol=PROTOCOL_VERSION + 1),
        encode(TopRequest(protocol=0, run_id=RUN, state=0, points=[[0.0]])),
    ],
    ids=["describe", "step", "top"],
)
def test_wrong_protocol_version(request_bytes):
    service = _service()
    err = _error(service.handle(request_bytes))
    assert err.code == "protocol"
    assert f"speaks {PROTOCOL_VERSION}" in err.message
    assert service._sub.calls == []


def test_wrong_kind_for_the_key():
    service = _service()
    assert _error(service.handle(_step(0), expect="top")).code == "wrong_kind"
    reply = encode(ErrorReply(run_id=RUN, code="x", message="a reply is not a request"))
    assert _error(service.handle(reply)).code == "wrong_kind"


def test_supplier_exception_is_reported_and_the_service_keeps_serving(caplog):
    service = _service(fail_above=10.0)
    err = _error(service.handle(_step(0, 100.0)))
    assert err.code == "subsystem_exception" and err.step == 0
    assert "Counting raised RuntimeError: u = 100.0 is out of range" in err.message
    assert "subsystem A failed" in caplog.text  # logged with its traceback for the supplier
    # still serving, still at step 0
    stepped = decode(service.handle(_step(0, 1.0)))
    assert isinstance(stepped, StepReply) and stepped.step == 0
    top = encode(TopRequest(run_id=RUN, state=1, points=[[0.0]]))
    assert isinstance(decode(service.handle(top)), TopReply)


def test_supplier_breaking_the_contract_is_reported():
    service = SubsystemService(WrongCount, "A")
    err = _error(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    assert err.code == "bad_values" and "relative order 1" in err.message


def test_a_new_describe_starts_a_new_run():
    service = _service()
    decode(service.handle(_step(0)))
    decode(service.handle(encode(DescribeRequest(run_id="run-2", subsystem="A"))))
    assert _error(service.handle(_step(0))).code == "wrong_run"  # run-1 is over
    assert decode(service.handle(_step(0, run_id="run-2"))).step == 0


def test_undecodable_request():
    err = _error(_service().handle(b"\xc1garbage"))
    assert err.code == "malformed" and err.run_id == "" and err.subsystem == "A"


# -- the window form of the z-query -------------------------------------------------------------------
def test_window_of_an_affine_top_reproduces_it():
    service = _service(x0=1.0, b=2.0)
    spec = WindowSpec(center=[0.5], axes=[[3.0]], tol=1e-10, max_samples=33)
    rep = decode(service.handle(_step(0, 0.5, window=spec)))
    assert isinstance(rep, StepReply) and rep.window is not None and rep.window.converged
    x1 = service._sub.x
    coeffs = np.asarray(rep.window.coefficients).reshape(1, rep.window.degree + 1)
    for theta in (-1.0, -0.3, 0.0, 0.7, 1.0):
        value, grad = evaluate(coeffs, np.array([theta]))
        u = 0.5 + 3.0 * theta
        np.testing.assert_allclose(value, [-x1 + 2.0 * u], rtol=0, atol=1e-12)
        np.testing.assert_allclose(grad, [[2.0 * 3.0]], rtol=1e-12, atol=1e-12)  # dy'/du * du/dtheta
    # and a z-query can ask for one at the same state
    top = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[0.5]], window=spec))))
    assert isinstance(top, TopReply) and top.window == rep.window


@pytest.mark.parametrize(
    ("window", "code"),
    [
        ({"center": [0.5, 1.0], "axes": [[1.0, 0.0]]}, "bad_size"),
        ({"center": [0.5], "axes": [[1.0, 2.0]]}, "bad_size"),
        ({"center": [math.nan], "axes": [[1.0]]}, "non_finite"),
        ({"center": [0.5], "axes": [[math.inf]]}, "non_finite"),
    ],
)
def test_bad_window_is_refused_before_stepping(window, code):
    service = _service()
    spec = WindowSpec(tol=1e-8, max_samples=9, **window)
    assert _error(service.handle(_step(0, window=spec))).code == code
    query = encode(TopRequest(run_id=RUN, state=0, points=[[0.5]], window=spec))
    assert _error(service.handle(query)).code == code
    assert service._sub.calls == []


# -- never raises -------------------------------------------------------------------------------------
def _check_reply(data: bytes) -> None:
    assert isinstance(data, bytes)
    reply = decode(data)  # raises if the service produced something undecodable
    assert isinstance(reply, ErrorReply | DescribeReply | StepReply | TopReply)
    if isinstance(reply, ErrorReply):
        assert reply.code and reply.message and reply.subsystem == "A"


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=512))
def test_handle_never_raises_on_arbitrary_bytes(data):
    service = _service()
    _check_reply(service.handle(data))
    _check_reply(service.handle(data, expect="step"))


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=8),
    st.binary(max_size=8),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(
    st.text(max_size=6), inner, max_size=3), max_leaves=12)
CLOSE_CALLS = st.sampled_from([
    RUN, "other", "A", "B", 0, 1, 2, PROTOCOL_VERSION + 1, 0.1, -0.5, math.nan, math.inf, True, [], [0.5],
    [0.5, 1.0], [math.nan], [[0.5]], [[math.inf]], [[0.5, 1.0]], {"x0": 3.0}, {"a": -1.0}, {"colour": 1},
    {"fail_above": 0.0}, {"x0": "text"},
])
near_valid = st.one_of(CLOSE_CALLS, CLOSE_CALLS, st.floats(-2.0, 2.0), values)
#: Valid requests of a run, as maps, to be mutated.
BASES = [
    msgpack.unpackb(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"x0": 0.5}))),
    msgpack.unpackb(_step(0)),
    msgpack.unpackb(_step(1, points=[[0.25]], jacobian=True)),
    msgpack.unpackb(encode(TopRequest(run_id=RUN, state=0, points=[[0.5]]))),
    msgpack.unpackb(encode(TopRequest(run_id=RUN, state=1, points=[[0.5], [1.0]], jacobian=True))),
    msgpack.unpackb(_step(0, window=WindowSpec(center=[0.5], axes=[[1.0]], tol=1e-8, max_samples=17))),
    msgpack.unpackb(encode(TopRequest(
        run_id=RUN, state=0, points=[[0.5]],
        window=WindowSpec(center=[0.5], axes=[[2.0]], tol=1e-8, max_samples=9)))),
]


@st.composite
def message_like(draw):
    """A valid request of the run with zero to three fields replaced, removed or added."""
    obj = dict(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(0, 3))):
        field = draw(st.sampled_from([*sorted(obj), "extra"]))
        if draw(st.integers(0, 3)) == 0:
            obj.pop(field, None)
        else:
            obj[field] = draw(near_valid)
    return msgpack.packb(obj, use_bin_type=True)


@settings(max_examples=400, deadline=None)
@given(st.lists(message_like(), min_size=1, max_size=6))
def test_handle_never_raises_on_message_like_input(payloads):
    service = _service()
    for data in payloads:
        _check_reply(service.handle(data))


class FailsAfterStepping(Counting):
    """top() raises once the state has passed x = 5: the step itself went through."""

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        if self.x > 5.0:
            raise RuntimeError("top is undefined past x = 5")
        return super().top(u)


def test_a_failure_after_stepping_is_the_answer_to_retries_too():
    service = _service(FailsAfterStepping)
    request = _step(0, 100.0, points=[[0.0]])  # x = 1 + 0.1 (-1 + 200) = 20.9 after the step
    first = service.handle(request)
    err = _error(first)
    assert err.code == "subsystem_exception" and "top is undefined past x = 5" in err.message
    # a retry of the same step gets the same answer and does not step again
    assert service.handle(request) == first
    assert len(service._sub.calls) == 1
    # the state has moved on: the next step is 1
    assert isinstance(decode(service.handle(_step(1, 0.0))), StepReply)


# -- several subsystems of one process: a batch of requests in one query -------------------------------
def _group(names=("b1", "b2", "b3")) -> dict[str, SubsystemService]:
    services = {n: SubsystemService(Counting, n, batch=names[0]) for n in names}
    for n, service in services.items():
        reply = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem=n, parameters={"x0": len(n)}))))
        assert isinstance(reply, DescribeReply) and reply.batch == names[0]
    return services


def _answer(services):
    return lambda name, data, phase: services[name].handle(data, expect=phase)


def test_a_batch_is_answered_as_its_requests_one_by_one():
    batched, single = _group(), _group()
    for k in range(3):
        requests = {n: _step(k, u=0.25 * (i + 1)) for i, n in enumerate(batched)}
        reply = decode(handle_batch(encode(BatchRequest(run_id=RUN, phase="step", requests=requests)),
                                    _answer(batched), batched))
        assert isinstance(reply, BatchReply) and set(reply.replies) == set(batched)
        for n, data in requests.items():
            assert reply.replies[n] == single[n].handle(data, expect="step")  # byte for byte
    top = {"b2": encode(TopRequest(run_id=RUN, state=3, points=[[0.1], [0.2]]))}
    reply = decode(handle_batch(encode(BatchRequest(run_id=RUN, phase="top", requests=top)), _answer(batched),
                                batched))
    assert decode(reply.replies["b2"]).top == [[-batched["b2"]._sub.x + 0.2], [-batched["b2"]._sub.x + 0.4]]


def test_a_request_refused_in_a_batch_is_refused_for_that_subsystem_only():
    services = _group()
    requests = {"b1": _step(0), "b2": _step(5)}  # b2: out of order
    reply = decode(handle_batch(encode(BatchRequest(run_id=RUN, phase="step", requests=requests)),
                                _answer(services), services))
    assert isinstance(decode(reply.replies["b1"]), StepReply)
    assert _error(reply.replies["b2"]).code == "out_of_order"


@pytest.mark.parametrize("payload, code, text", [
    (b"\xc1garbage", "malformed", "not valid msgpack"),
    (encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[0.5])), "wrong_kind", "serves batch requests"),
    (encode(BatchRequest(run_id=RUN, phase="step", requests={"b9": b"x"})), "wrong_subsystem",
     "serves b1, b2, b3, not b9"),
    (msgpack.packb({"kind": "batch", "run_id": RUN, "phase": "describe", "requests": {"b1": b"x"}}), "schema",
     "phase"),
])
def test_a_bad_batch_gets_an_error_and_nothing_is_answered(payload, code, text):
    services = _group()
    answered = []
    reply = _error(handle_batch(payload, lambda *a: answered.append(a) or b"", services))
    assert reply.code == code and text in reply.message
    assert answered == []


class NoTop(Counting):
    """Breaks rule 5: top() has no value for its output."""

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"x": 0.0}


@pytest.mark.parametrize("window", [None, WindowSpec(center=[0.5], axes=[[0.25]], tol=1e-8, max_samples=17)])
def test_a_top_without_its_output_is_named_at_points_and_in_windows(window):
    service = _service(NoTop)
    points = [] if window is not None else [[0.5]]
    err = _error(service.handle(_step(0, points=points, window=window), expect="step"))
    assert err.code == "bad_values" and "top() returned no value for 'y'" in err.message

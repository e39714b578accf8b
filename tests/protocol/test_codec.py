"""The codec at the byte level: every message type round-trips exactly; malformed input raises.

The one rule for arrays: a vector is a msgpack array of float64 (marker 0xcb), a matrix an array of rows.
"""

from __future__ import annotations

import math
import struct

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim_bus import PROTOCOL_VERSION
from cosim_bus.errors import ProtocolError
from cosim_bus.protocol import (
    BatchReply,
    BatchRequest,
    Capabilities,
    Checkpoint,
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    OutputInfo,
    PortInfo,
    RestoreReply,
    RestoreRequest,
    RunRows,
    RunStatus,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    WindowFit,
    WindowSpec,
    decode,
    encode,
    pack,
)
from cosim_bus.protocol.codec import MAX_MESSAGE_BYTES

#: Values that a float64 round trip must keep bit for bit.
AWKWARD = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1.7976931348623157e308, 0.1, 1 / 3, -2.5]

SAMPLES = {
    "describe": DescribeRequest(run_id="run-1", subsystem="A",
                                parameters={"fct": "tan", "x0": [1.0, -0.0, 1e-300], "n": 3,
                                            "nested": {"flag": True, "name": "x"}}),
    "description": DescribeReply(
        run_id="run-1", subsystem="A",
        inputs=[PortInfo(name="u", unit="m/s"), PortInfo(name="v")],
        outputs=[OutputInfo(name="y", order=2, unit="m"), OutputInfo(name="w", order=0)],
        capabilities=Capabilities(jacobian=True),
        initial=[[1e-300, -0.0], []],
        software="cosim-bus 0.1.0; test",
    ),
    "step": StepRequest(run_id="run-1", step=7, t=0.7000000000000001, dt=0.1, inputs=AWKWARD,
                        points=[AWKWARD, [-x for x in AWKWARD]], jacobian=True),
    "stepped": StepReply(run_id="run-1", subsystem="A", step=7, derivatives=[[1.0, -0.0], [1e-300]],
                         top=[[3.0, 4.0], [5.0, 6.0]], jacobian=[[[1.0, 0.0]], [[-0.0, 1e-300]]]),
    "top": TopRequest(run_id="run-1", state=8, points=[[1.0, 2.0], [1e-300, -0.0]], jacobian=False),
    "top_values": TopReply(run_id="run-1", subsystem="A", state=8, top=[[-0.0, 1e-300]],
                           jacobian=[[[2.0, 3.0], [4.0, 5.0]]]),
    "restore": RestoreRequest(run_id="run-1", state=12),
    "restored": RestoreReply(run_id="run-1", subsystem="A", state=12, derivatives=[[1e-300, -0.0], []]),
    "error": ErrorReply(run_id="run-1", subsystem="A", step=3, code="out_of_order",
                        message="expected step 2, got step 3"),
    "error without run": ErrorReply(code="malformed", message="payload is not valid msgpack"),
    # the window form of the z-query
    "step with window": StepRequest(
        run_id="run-1", step=0, t=0.0, dt=0.1, inputs=[1.0, -0.0],
        window=WindowSpec(center=[1.0, -0.0], axes=[[1e-300, 0.0], [0.0, 2.5]], tol=1e-10, max_samples=129)),
    "stepped with window": StepReply(
        run_id="run-1", subsystem="A", step=0, derivatives=[[1.0]],
        window=WindowFit(degree=2, coefficients=[1.0, -0.0, 1e-300, 0.5], error=[1e-16], converged=True,
                         samples=9)),
    "top with window": TopRequest(
        run_id="run-1", state=1, points=[[0.0, 0.0]],
        window=WindowSpec(center=[0.0, 0.0], axes=[[1.0, 1.0]], tol=0.5, max_samples=2)),
    "batch": BatchRequest(run_id="run-1", phase="step", requests={"A": b"\x81\xa4kind\xa4step", "B-2": b""}),
    "batch_replies": BatchReply(run_id="run-1", replies={"A": b"\x00\xff"}),
    "top_values with window": TopReply(
        run_id="run-1", subsystem="A", state=1, top=[[0.0]],
        window=WindowFit(degree=0, coefficients=[-0.0], error=[0.0], converged=False, samples=1)),
    # what the coordinator publishes for cosim watch, and what a service keeps on its own disk
    "run_status": RunStatus(run_id="run-1", status="completed", step=100, steps_planned=100, message="done",
                            late_max_abs_g=4.25e-05, final_z={"z": -0.088331, "w": None}),
    "run_rows": RunRows(run_id="run-1", columns=["t", "z.z"], rows=[[0.0, 1.0], [0.1, None]]),
    "checkpoint": Checkpoint(run_id="run-1", state=3, data=b"\x00\x01", reply=b"\x81", attempt=1),
}


def _floats(obj):
    """Every float in a nested structure, in order."""
    if isinstance(obj, float):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _floats(v)
    elif isinstance(obj, list | tuple):
        for v in obj:
            yield from _floats(v)


def _bits(x: float) -> bytes:
    return struct.pack(">d", x)


# -- round trips --------------------------------------------------------------------------------------
@pytest.mark.parametrize("sample", SAMPLES)
def test_every_message_type_round_trips(sample):
    message = SAMPLES[sample]
    data = encode(message)
    assert isinstance(data, bytes)
    back = decode(data)
    assert type(back) is type(message)
    assert back == message
    assert back.kind == sample.split()[0] and back.protocol == PROTOCOL_VERSION
    assert encode(back) == data  # byte for byte
    # floats exactly, sign of zero included (== cannot see -0.0 vs 0.0)
    before = list(_floats(message.model_dump(mode="python")))
    after = list(_floats(back.model_dump(mode="python")))
    assert [_bits(x) for x in after] == [_bits(x) for x in before]


def _as_fields(message):
    """The keyword arguments of ``pack`` that stand for ``message``: only the fields it set, nested models
    as dicts."""
    dumped = message.model_dump(mode="python")
    return {name: dumped[name] for name in message.model_fields_set}


@pytest.mark.parametrize("sample", SAMPLES)
def test_pack_gives_the_bytes_of_encode(sample):
    message = SAMPLES[sample]
    assert pack(type(message), **_as_fields(message)) == encode(message)


@settings(max_examples=100, deadline=None)
@given(inputs=st.lists(st.floats(allow_nan=False), max_size=4), step=st.integers(0, 2**40),
       tol=st.floats(1e-15, 0.5), samples=st.integers(2, 4096), converged=st.booleans(),
       coefficients=st.lists(st.floats(), max_size=9))
def test_pack_gives_the_bytes_of_encode_for_the_messages_of_a_step(inputs, step, tol, samples, converged,
                                                                  coefficients):
    window = {"center": inputs, "axes": [inputs], "tol": tol, "max_samples": samples, "degree": 8}
    request = StepRequest(run_id="r", step=step, t=0.5, dt=0.1, inputs=inputs, window=WindowSpec(**window))
    assert pack(StepRequest, run_id="r", step=step, t=0.5, dt=0.1, inputs=inputs, window=window) == \
        encode(request)
    fit = {"degree": 3, "coefficients": coefficients, "error": inputs, "converged": converged,
           "samples": samples}
    reply = StepReply(run_id="r", subsystem="A", step=step, derivatives=[inputs], window=WindowFit(**fit))
    assert pack(StepReply, run_id="r", subsystem="A", step=step, derivatives=[inputs], window=fit) == \
        encode(reply)


def test_pack_refuses_unknown_and_missing_fields():
    with pytest.raises(TypeError, match="unknown fields colour"):
        pack(TopRequest, run_id="r", state=0, points=[[0.0]], colour=1)
    with pytest.raises(TypeError, match="missing field 'state'"):
        pack(TopRequest, run_id="r", points=[[0.0]])


def test_the_samples_cover_every_kind():
    from cosim_bus.protocol.codec import _KINDS

    assert {m.kind for m in SAMPLES.values()} == set(_KINDS)


def test_on_the_wire_a_message_is_a_map_with_its_kind_and_vectors_of_float64():
    data = encode(SAMPLES["step"])
    raw = msgpack.unpackb(data, raw=False)
    assert raw["kind"] == "step" and raw["protocol"] == PROTOCOL_VERSION and raw["run_id"] == "run-1"
    assert raw["inputs"] == AWKWARD and isinstance(raw["points"][0], list)
    # 1e-300 and -0.0 travel as float64: marker 0xcb then the 8 big-endian bytes of the double
    assert b"\xcb" + _bits(1e-300) in data
    assert b"\xcb" + _bits(-0.0) in data


def test_integers_sent_for_floats_are_floats_after_decoding():
    data = msgpack.packb({"kind": "step", "run_id": "r", "step": 0, "t": 0, "dt": 1, "inputs": [2, -3]})
    msg = decode(data)
    assert msg.t == 0.0 and isinstance(msg.t, float)
    assert msg.inputs == [2.0, -3.0] and all(isinstance(v, float) for v in msg.inputs)


def test_non_finite_values_are_representable():
    """The codec carries NaN and infinities; the receiver decides where they are refused."""
    msg = StepReply(run_id="r", subsystem="A", step=0, derivatives=[[math.nan, math.inf, -math.inf]])
    back = decode(encode(msg))
    assert math.isnan(back.derivatives[0][0])
    assert back.derivatives[0][1:] == [math.inf, -math.inf]


def test_decode_accepts_bytearray_and_memoryview():
    data = encode(SAMPLES["top"])
    assert decode(bytearray(data)) == SAMPLES["top"]
    assert decode(memoryview(data)) == SAMPLES["top"]


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(
    inputs=st.lists(finite_or_not, max_size=8),
    points=st.lists(st.lists(finite_or_not, max_size=4), max_size=4),
    t=st.floats(allow_nan=False, allow_infinity=False),
    step=st.integers(0, 2**63 - 1),
)
def test_step_requests_round_trip_bit_for_bit(inputs, points, t, step):
    msg = StepRequest(run_id="r", step=step, t=t, dt=0.1, inputs=inputs, points=points)
    data = encode(msg)
    back = decode(data)
    assert encode(back) == data
    assert [_bits(x) for x in back.inputs] == [_bits(x) for x in inputs]
    assert [[_bits(x) for x in row] for row in back.points] == [[_bits(x) for x in row] for row in points]
    assert back.step == step and _bits(back.t) == _bits(t)


# -- malformed input ----------------------------------------------------------------------------------
STEP = {"protocol": PROTOCOL_VERSION, "run_id": "r", "kind": "step", "step": 0, "t": 0.0, "dt": 0.1,
        "inputs": [1.0]}


def _packed(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


MALFORMED = {
    # not msgpack at all
    "reserved byte": (b"\xc1", "malformed", "not valid msgpack"),
    "truncated": (encode(SAMPLES["step"])[:-3], "malformed", "not valid msgpack"),
    "trailing bytes": (encode(SAMPLES["step"]) + b"\x00", "malformed", "not valid msgpack"),
    "empty": (b"", "malformed", "not valid msgpack"),
    "non-str map key": (_packed({1: 2}), "malformed", "not valid msgpack"),
    # msgpack, but not a message
    "a list": (_packed([STEP]), "malformed", "expected a map with a 'kind' field"),
    "an integer": (_packed(42), "malformed", "expected a map"),
    "a string": (_packed("step"), "malformed", "expected a map"),
    "missing kind": (_packed(_without(STEP, "kind")), "malformed", "'kind'"),
    "kind as bytes key": (_packed({b"kind": "step"}), "malformed", "'kind'"),
    # unknown kinds
    "unknown kind": (_packed(dict(STEP, kind="restart")), "unknown_kind", "'restart'"),
    "non-string kind": (_packed(dict(STEP, kind=5)), "unknown_kind", "5"),
    # the schema of a known kind
    "string for an int": (_packed(dict(STEP, step="one")), "schema", "step.step"),
    "string for a float": (_packed(dict(STEP, t="0.5")), "schema", "step.t"),
    "bool for an int": (_packed(dict(STEP, step=True)), "schema", "step.step"),
    "float for an int": (_packed(dict(STEP, step=1.0)), "schema", "step.step"),
    "string for a vector": (_packed(dict(STEP, inputs="abc")), "schema", "step.inputs"),
    "bytes for a vector": (_packed(dict(STEP, inputs=b"\x00" * 8)), "schema", "step.inputs"),
    "vector of strings": (_packed(dict(STEP, inputs=["1.0"])), "schema", "step.inputs.0"),
    "flat matrix": (_packed(dict(STEP, points=[1.0, 2.0])), "schema", "step.points.0"),
    "extra field": (_packed(dict(STEP, colour="red")), "schema",
                    "step.colour: Extra inputs are not permitted"),
    "missing field": (_packed(_without(STEP, "dt")), "schema", "step.dt: Field required"),
    "negative step": (_packed(dict(STEP, step=-1)), "schema", "step.step"),
    "zero dt": (_packed(dict(STEP, dt=0.0)), "schema", "step.dt"),
    "bad run id": (_packed(dict(STEP, run_id="has space")), "schema", "step.run_id"),
    "string protocol": (_packed(dict(STEP, protocol="1")), "schema", "step.protocol"),
    "no points in a z-query": (_packed({"run_id": "r", "kind": "top", "state": 0, "points": []}), "schema",
                               "top.points"),
    "window without axes": (
        _packed(dict(STEP, window={"center": [1.0], "axes": [], "tol": 1e-6, "max_samples": 9})), "schema",
        "step.window.axes"),
    "window with an unknown field": (
        _packed(dict(STEP, window={"center": [1.0], "axes": [[1.0]], "tol": 1e-6, "max_samples": 9,
                                   "deg": 3})),
        "schema", "step.window.deg"),
    "order out of range": (
        _packed(dict(msgpack.unpackb(encode(SAMPLES["description"])),
                     outputs=[{"name": "y", "order": -1, "unit": ""}])),
        "schema", "description.outputs.0.order"),
}


@pytest.mark.parametrize(("data", "code", "text"), MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_input_raises_protocol_error(data, code, text):
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.code == code
    assert text in str(info.value)


def test_over_size_payload_is_refused_before_unpacking():
    data = b"\x00" * (MAX_MESSAGE_BYTES + 1)  # would be a valid msgpack stream of zeros
    with pytest.raises(ProtocolError, match="exceeds the limit") as info:
        decode(data)
    assert info.value.code == "too_large"
    assert str(MAX_MESSAGE_BYTES + 1) in str(info.value)


def test_schema_errors_name_the_kind_and_the_fields():
    with pytest.raises(ProtocolError) as info:
        decode(_packed(dict(STEP, step="one", t=[1], colour=1)))
    text = str(info.value)
    assert "message of kind 'step'" in text
    for field in ("step.step", "step.t", "step.colour"):
        assert field in text


def test_decoding_is_not_fooled_by_a_reply_kind_with_request_fields():
    """The kind selects the schema: a 'stepped' message must carry a StepReply's fields."""
    with pytest.raises(ProtocolError) as info:
        decode(_packed(dict(STEP, kind="stepped")))
    assert info.value.code == "schema"


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_raise_protocol_error_or_decode(data):
    try:
        msg = decode(data)
    except ProtocolError as exc:
        assert exc.code in {"malformed", "unknown_kind", "schema", "too_large"}
    else:  # astronomically unlikely, but then it must be a message that re-encodes
        decode(encode(msg))


@pytest.mark.parametrize("bad", ["A\n", "a b", "", "x" * 65, "a/b", "*"])
def test_a_key_segment_is_the_whole_name(bad):
    from cosim_bus.protocol import keys

    with pytest.raises(ValueError, match="may hold only"):
        keys.check_segment(bad, "subsystem name")

"""A service's checkpoints on its own disk are protocol messages (``Checkpoint``, schemas/checkpoint.schema.json);
a checkpoint written as a plain map by an earlier version still restores."""

from __future__ import annotations

import math

import msgpack
import pytest

from cosim_bus.protocol import (
    Checkpoint,
    DescribeReply,
    DescribeRequest,
    RestoreReply,
    RestoreRequest,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    decode,
    encode,
)
from cosim_bus.runtime.service import SubsystemService

from ..conftest import load_script
from ..fmi.test_fmi import ROOT

SubsystemA = load_script(ROOT / "services" / "paper_a.py", "checkpoint_paper_a").SubsystemA
RUN = "ckpt"


def test_checkpoints_are_messages_and_old_ones_still_restore(tmp_path):
    service = SubsystemService(SubsystemA, "A", tmp_path, run_id=RUN)
    decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    for k in range(2):
        decode(service.handle(encode(StepRequest(run_id=RUN, step=k, t=0.1 * k, dt=0.1, inputs=[0.2]))))
    path = tmp_path / f"A.{RUN}.2.ckpt"
    saved = decode(path.read_bytes())
    assert isinstance(saved, Checkpoint) and (saved.state, saved.run_id) == (2, RUN) and saved.reply
    restored = decode(service.handle(encode(RestoreRequest(run_id=RUN, state=2))))
    assert isinstance(restored, RestoreReply)
    # the same checkpoint as an earlier version wrote it: a plain map without kind
    path.write_bytes(msgpack.packb({"run": RUN, "state": 2, "data": saved.data, "reply": saved.reply,
                                    "attempt": 0}, use_bin_type=True))
    again = decode(service.handle(encode(RestoreRequest(run_id=RUN, state=2))))
    assert isinstance(again, RestoreReply) and again.derivatives == restored.derivatives


# (module, class, parameters, a typical input): every service class that can save and restore its state
CLASSES = [
    ("paper_a", "SubsystemA", {"fct": "tan", "integrator": "rk4"}, 0.2),
    ("paper_b", "SubsystemB", {"integrator": "heun"}, 0.2),
    ("lti", "LTI", {"A": [[0.0, 1.0], [-2.0, -0.5]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]], "x0": [0.3, -0.1],
                    "integrator": "rk4"}, 0.5),
    ("electric", "CapacitiveBranch", {"diode": True, "R_s": 0.0}, 0.5),
    ("electric", "InductiveBranch", {"diode": True}, 0.5),
    ("electric", "CurrentSource", {}, None),
    ("mechanical", "SpringChain", {}, 10.0),
    ("mechanical", "Load", {}, 20.0),
    ("refrigeration", "Evaporator", {}, 12.0),
    ("refrigeration", "SuctionLine", {}, 3.5),
]


def bits(values: list) -> list:
    """Floats (nested in lists) as their exact bit patterns."""
    return [bits(v) if isinstance(v, list) else float(v).hex() for v in values]


@pytest.mark.parametrize(("module", "cls", "parameters", "u"), CLASSES, ids=[f"{m}.{c}" for m, c, *_ in CLASSES])
def test_restoring_checkpoint_k_gives_the_outputs_seen_right_after_step_k(tmp_path, module, cls, parameters, u):
    """Step a service k = 3 times, step it twice more, restore state k: its outputs, their derivatives and y^(q)
    are those right after step k, bit for bit, and the steps after it give the same replies again."""
    factory = getattr(load_script(ROOT / "services" / f"{module}.py", f"restore_{module}"), cls)
    service = SubsystemService(factory, "S", tmp_path, run_id=RUN)
    described = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="S", parameters=parameters))))
    assert isinstance(described, DescribeReply) and described.capabilities.checkpoints, described
    n_in = len(described.inputs)

    def inputs(k: int) -> list[float]:
        return [u * (1.0 + 0.1 * math.sin(k + j)) for j in range(n_in)] if n_in else []

    def step(k: int) -> bytes:
        points = [inputs(k + 1)] if n_in else []
        reply = service.handle(encode(StepRequest(run_id=RUN, step=k, t=0.05 * k, dt=0.05, inputs=inputs(k),
                                                  points=points)))
        assert isinstance(decode(reply), StepReply), decode(reply)
        return reply

    def top(state: int) -> list:
        reply = decode(service.handle(encode(TopRequest(run_id=RUN, state=state, points=[inputs(state),
                                                                                         inputs(state + 7)]))))
        assert isinstance(reply, TopReply), reply
        return bits(reply.top)

    k = 3
    replies = [step(i) for i in range(k)]
    after_k = bits(decode(replies[-1]).derivatives), top(k)
    later = [step(k), step(k + 1)]
    assert top(k + 2) != after_k[1] or not n_in  # the state has moved on (and y^(q) there is known)
    restored = decode(service.handle(encode(RestoreRequest(run_id=RUN, state=k))))
    assert isinstance(restored, RestoreReply) and restored.state == k, restored
    assert (bits(restored.derivatives), top(k)) == after_k
    assert [step(k), step(k + 1)] == later  # the same replies, byte for byte

"""Inputs over a step and repeated steps: what the service does with input derivatives, repeatable steps
and later attempts of the same step (the passes of ``coupling = "iterate"``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim_bus import Description, Inputs, Subsystem
from cosim_bus.protocol import DescribeReply, DescribeRequest, ErrorReply, StepReply, StepRequest, decode, encode
from cosim_bus.runtime.service import SubsystemService

RUN = "run-1"


class Ramp(Subsystem):
    """x' = u(t) by RK4 (exact for u of degree <= 3), y = x of order 1; can save and restore its state."""

    def __init__(self, x0: float = 0.0, order: int = 3, fail_on_repeat: bool = False) -> None:
        self.x = float(x0)
        self.order = order
        self.fail_on_repeat = fail_on_repeat
        self.steps: list[float] = []  # not part of the state: what the test sees of every call

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 1}, input_order=self.order)

    def step(self, t, dt, u):
        if self.fail_on_repeat and t in self.steps:
            raise RuntimeError("refuses to repeat a step")
        self.steps.append(t)
        k1 = u.at(t)["u"]
        k2 = u.at(t + dt / 2)["u"]
        k4 = u.at(t + dt)["u"]
        self.x += dt / 6 * (k1 + 4 * k2 + k4)

    def derivatives(self):
        return {"y": [self.x]}

    def top(self, u):
        return {"y": u["u"]}

    def save_state(self) -> bytes:
        return np.float64(self.x).tobytes()

    def restore_state(self, data: bytes) -> None:
        self.x = float(np.frombuffer(data)[0])


class Held(Ramp):
    """The same model without checkpoints and with inputs held."""

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 1})

    save_state = Subsystem.save_state  # type: ignore[assignment]
    restore_state = Subsystem.restore_state  # type: ignore[assignment]


def service(cls=Ramp, **params) -> SubsystemService:
    svc = SubsystemService(cls, "A")
    reply = decode(svc.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters=params))))
    assert isinstance(reply, DescribeReply), reply
    return svc


def step(svc, k, u, du=(), attempt=0, repeatable=False, dt=0.5):
    return decode(svc.handle(encode(StepRequest(run_id=RUN, step=k, t=k * dt, dt=dt, inputs=[u],
                                                input_derivatives=[[d] for d in du], attempt=attempt,
                                                repeatable=repeatable))))


def test_inputs_are_a_mapping_of_the_values_and_a_polynomial_over_the_step():
    u = Inputs({"a": 1.0, "b": -2.0}, t=3.0, derivatives=[{"a": 2.0, "b": 0.0}, {"a": 6.0, "b": 1.0}])
    assert dict(u) == {"a": 1.0, "b": -2.0} and len(u) == 2 and u.order == 2 and u.t == 3.0
    at = u.at(3.5)
    assert at["a"] == pytest.approx(1.0 + 2.0 * 0.5 + 6.0 * 0.25 / 2) and at["b"] == pytest.approx(-2.0 + 0.125)
    assert u.derivative("a", 1) == 2.0 and u.derivative("a", 2) == 6.0 and u.derivative("a", 3) == 0.0
    held = Inputs({"a": 1.0}, t=0.0)
    assert held.order == 0 and held.at(0.7) == {"a": 1.0}


@pytest.mark.parametrize("bad", [-1, 5, 1.5, True])
def test_an_input_order_out_of_range_is_refused(bad):
    with pytest.raises(ValueError, match="input_order"):
        Description(inputs=["u"], outputs={"y": 1}, input_order=bad)


def test_the_description_tells_the_input_order_and_whether_steps_can_be_repeated():
    svc = SubsystemService(Ramp, "A")
    d = decode(svc.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"order": 2}))))
    assert d.capabilities.input_order == 2 and d.capabilities.repeat
    d = decode(SubsystemService(Held, "A").handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    assert d.capabilities.input_order == 0 and not d.capabilities.repeat


def test_input_derivatives_reach_the_step_as_a_polynomial():
    svc = service()
    # u(t) = 1 + 2 t + 3 t^2 on [0, 0.5]: x(0.5) = 0.5 + 0.25 + 0.125 (Simpson, exact for this u)
    rep = step(svc, 0, 1.0, du=(2.0, 6.0))
    assert isinstance(rep, StepReply)
    assert rep.derivatives == [[pytest.approx(0.875, abs=1e-15)]]


def test_more_derivatives_than_the_declared_order_are_refused_before_stepping():
    svc = service(order=1)
    rep = step(svc, 0, 1.0, du=(2.0, 6.0))
    assert isinstance(rep, ErrorReply) and rep.code == "input_order"
    assert "input_order" in rep.message and svc._sub.steps == []


def test_non_finite_or_missized_input_derivatives_are_refused():
    svc = service()
    rep = step(svc, 0, 1.0, du=(math.nan,))
    assert isinstance(rep, ErrorReply) and rep.code == "non_finite"
    raw = decode(svc.handle(encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.5, inputs=[1.0],
                                               input_derivatives=[[1.0, 2.0]]))))
    assert isinstance(raw, ErrorReply) and raw.code == "bad_size"


def test_a_repeated_step_starts_again_from_the_state_before_it():
    svc = service()
    first = step(svc, 0, 1.0, du=(0.0,), repeatable=True)
    again = step(svc, 0, 1.0, du=(4.0,), attempt=1, repeatable=True)
    fresh = service()
    single = step(fresh, 0, 1.0, du=(4.0,))
    assert first.derivatives == [[0.5]]
    assert again.derivatives == single.derivatives == [[0.5 + 4.0 * 0.125]]
    assert again.attempt == 1
    # the next step goes on from the repeated one
    assert step(svc, 1, 1.0).derivatives == step(fresh, 1, 1.0).derivatives


def test_a_repeat_may_step_over_part_of_the_step_from_the_state_before_it():
    # the start-up passes of an iterated first step: the same step from its checkpoint, over dt / 3 and 2 dt / 3
    svc = service()
    step(svc, 0, 1.0, du=(2.0,), repeatable=True, dt=0.5 / 3)
    part = step(svc, 0, 1.0, du=(2.0,), attempt=1, repeatable=True, dt=1.0 / 3)
    whole = step(svc, 0, 1.0, du=(2.0,), attempt=2, repeatable=True, dt=0.5)
    assert part.derivatives == step(service(), 0, 1.0, du=(2.0,), dt=1.0 / 3).derivatives
    assert whole.derivatives == step(service(), 0, 1.0, du=(2.0,), dt=0.5).derivatives
    assert svc._sub.steps == [0.0, 0.0, 0.0]


def test_a_service_restored_after_a_step_can_still_repeat_it(tmp_path):
    # a service killed during the fast loop of a repeatable step comes back restored to the state after it
    # (its checkpoint on disk); the step's next pass must repeat it from the state before it, also on disk
    from cosim_bus.protocol import RestoreReply, RestoreRequest

    def durable() -> SubsystemService:
        svc = SubsystemService(Ramp, "A", tmp_path)
        assert isinstance(decode(svc.handle(encode(DescribeRequest(run_id=RUN, subsystem="A")))), DescribeReply)
        return svc

    first = durable()
    step(first, 0, 1.0, repeatable=True)  # state 1
    step(first, 1, 1.0, repeatable=True)  # state 2, the step from state 1 kept
    back = durable()  # the restarted process
    assert isinstance(decode(back.handle(encode(RestoreRequest(run_id=RUN, state=2)))), RestoreReply)
    again = step(back, 1, 1.0, du=(4.0,), attempt=1, repeatable=True)
    assert isinstance(again, StepReply), again
    alone = service()
    step(alone, 0, 1.0)
    assert again.derivatives == step(alone, 1, 1.0, du=(4.0,)).derivatives


def test_a_retried_attempt_is_answered_from_the_cache():
    svc = service()
    step(svc, 0, 1.0, repeatable=True)
    a = step(svc, 0, 2.0, attempt=1, repeatable=True)
    b = step(svc, 0, 2.0, attempt=1, repeatable=True)
    assert a == b and len(svc._sub.steps) == 2


def test_a_repeat_without_a_kept_state_is_refused():
    svc = service()
    step(svc, 0, 1.0)  # not repeatable: no state kept
    rep = step(svc, 0, 1.0, attempt=1)
    assert isinstance(rep, ErrorReply) and rep.code == "no_checkpoint"
    assert "repeatable" in rep.message


def test_a_class_without_checkpoints_cannot_repeat():
    svc = service(Held)
    rep = step(svc, 0, 1.0, repeatable=True)
    assert isinstance(rep, ErrorReply) and rep.code == "no_checkpoints"
    assert "save_state" in rep.message and svc._sub.steps == []


def test_a_pass_that_fails_leaves_the_state_of_the_last_completed_step():
    svc = service(fail_on_repeat=True)
    step(svc, 0, 1.0, repeatable=True)  # x = 0.5
    rep = step(svc, 0, 3.0, attempt=1, repeatable=True)
    assert isinstance(rep, ErrorReply) and "refuses to repeat" in rep.message
    assert svc._sub.x == 0.0 and svc._state == 0  # back before step 0, not half-way through it


def test_attempts_are_bounded():
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[1.0], attempt=65)
    with pytest.raises(ValidationError):
        StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[1.0], input_derivatives=[[0.0]] * 5)


def test_a_step_may_be_redone_from_two_steps_on():
    # a step checked by its two half steps and found too long is redone shorter from the state before it
    svc = service()
    step(svc, 0, 1.0, repeatable=True, dt=0.5)  # the whole step: state 1
    step(svc, 0, 1.0, attempt=1, repeatable=True, dt=0.25)  # its first half, from the state before it
    step(svc, 1, 1.0, repeatable=True, dt=0.25)  # its second half: state 2
    again = step(svc, 0, 1.0, attempt=2, repeatable=True, dt=0.1)  # redone shorter: state 1 again
    assert isinstance(again, StepReply) and again.derivatives == step(service(), 0, 1.0, dt=0.1).derivatives
    nxt = step(svc, 1, 1.0, repeatable=True, dt=0.1)  # and on from there
    alone = service()
    step(alone, 0, 1.0, dt=0.1)
    assert nxt.derivatives == step(alone, 1, 1.0, dt=0.1).derivatives


def test_no_step_is_redone_from_three_steps_on():
    svc = service()
    for k in range(3):
        step(svc, k, 1.0, repeatable=True)
    rep = step(svc, 0, 1.0, attempt=1, repeatable=True)
    assert isinstance(rep, ErrorReply) and rep.code == "out_of_order"
    assert isinstance(step(svc, 1, 1.0, attempt=1, repeatable=True), StepReply)  # two steps back: kept

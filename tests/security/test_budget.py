"""The model-extraction budget: a supplier caps the z-queries per step and the window width it answers.

In memory: what counts, when a request is refused (before anything is stepped or evaluated), and that a
retried step is not counted twice. Over the bus::

    cosim router ──┬── cosim serve paper_a.py:SubsystemA --name A --max-queries-per-step 4 --max-window 0.5
                   ├── cosim serve paper_b.py:SubsystemB --name B
                   └── cosim coordinate fig6a.toml  (n eps0 = 1: refused; n = 5: refused; eps0 = 0.5, n = 1: runs)
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
import pytest

from cosim_bus import Description, Subsystem
from cosim_bus.protocol import (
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
from cosim_bus.runtime.results import read_results
from cosim_bus.runtime.service import QueryBudget, SubsystemService

from ..bus.conftest import Processes, cosim
from ..conftest import paper_system

RUN = "budget"


class Affine(Subsystem):
    """x' = u, y = x (q = 1): y' = u at a trial input u."""

    def __init__(self) -> None:
        self.x = 0.0
        self.steps = 0

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 1})

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        self.x += dt * u["u"]
        self.steps += 1

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [self.x]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"y": u["u"]}


def _service(**budget: float) -> SubsystemService:
    service = SubsystemService(Affine, "A", run_id=RUN, budget=QueryBudget(**budget))
    decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    return service


def _step(k: int, points: int = 0, window: WindowSpec | None = None) -> bytes:
    return encode(StepRequest(run_id=RUN, step=k, t=0.1 * k, dt=0.1, inputs=[1.0], points=[[0.5]] * points,
                              window=window))


def _top(state: int, points: int = 1, window: WindowSpec | None = None) -> bytes:
    return encode(TopRequest(run_id=RUN, state=state, points=[[0.5]] * points, window=window))


def test_points_count_per_state_and_an_over_budget_request_is_refused_before_stepping():
    service = _service(max_queries_per_step=3)
    assert isinstance(decode(service.handle(_top(0, 3))), TopReply)  # state 0: 3 of 3
    err = decode(service.handle(_top(0, 1)))
    assert isinstance(err, ErrorReply) and err.code == "budget"
    assert "at most 3 z-queries per step" in err.message and "--max-queries-per-step" in err.message
    assert "3 answered, this request asks for 1 point" in err.message
    # a step asking for 4 points at the new state is refused whole, and nothing is stepped
    err = decode(service.handle(_step(0, points=4)))
    assert isinstance(err, ErrorReply) and err.code == "budget" and service._sub.steps == 0
    first = service.handle(_step(0, points=2))  # state 1: 2 of 3
    assert isinstance(decode(first), StepReply) and service._sub.steps == 1
    assert service.handle(_step(0, points=2)) == first  # a retry: answered from cache, not counted again
    assert isinstance(decode(service.handle(_top(1, 1))), TopReply)  # 3 of 3
    assert decode(service.handle(_top(1, 1))).code == "budget"
    assert isinstance(decode(service.handle(_step(1, points=3))), StepReply)  # a new state, a new budget
    assert service.refused_over_budget == 3


class RepeatableAffine(Affine):
    """Affine that can save and restore its state: the coordinator's coupling = "iterate" may repeat its steps."""

    def save_state(self) -> bytes:
        return np.float64(self.x).tobytes()

    def restore_state(self, data: bytes) -> None:
        self.x = float(np.frombuffer(data)[0])


def test_every_pass_of_a_repeated_step_counts_against_the_same_steps_budget():
    # repeating a step from its checkpoint reveals y at another state: the repeats share the step's budget,
    # and the refusal says that the repeats (iterate) spent it
    service = SubsystemService(RepeatableAffine, "A", run_id=RUN, budget=QueryBudget(max_queries_per_step=4))
    decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))

    def step(attempt: int) -> object:
        return decode(service.handle(encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[1.0],
                                                        points=[[0.5]] * 2, repeatable=True, attempt=attempt))))

    assert isinstance(step(0), StepReply) and isinstance(step(1), StepReply)  # 2 + 2 of 4
    err = step(2)
    assert isinstance(err, ErrorReply) and err.code == "budget"
    assert "repeated" in err.message and 'coupling = "extrapolate"' in err.message
    assert service._sub.x == pytest.approx(0.1)  # the refused pass stepped nothing: the state of pass 2 is kept


def test_the_coordinator_says_before_step_0_that_iterate_spends_the_budget_per_pass():
    from cosim_bus.protocol import Capabilities, DescribeReply
    from cosim_bus.runtime.diagnostics import budget_notes
    from cosim_bus.runtime.plan import compile_plan

    system = paper_system("coupling")
    desc = {n: DescribeReply(run_id=RUN, subsystem=n, inputs=[{"name": "u"}], outputs=[{"name": "y", "order": 2}],
                             capabilities=Capabilities(repeat=True, input_order=3,
                                                       max_queries_per_step=64 if n == "A" else None),
                             initial=[[1.0, 1.0]]) for n in ("A", "B")}
    notes = budget_notes(compile_plan(system.settings, desc), system.settings.coordinator, desc)
    assert any(line.startswith("subsystem A answers 64 z-queries per step at most, and coupling = \"iterate\"")
               for line in notes), notes
    assert not any(line.startswith("subsystem B") for line in notes)


def test_a_window_takes_at_most_what_is_left_and_counts_its_samples():
    wide = WindowSpec(center=[0.0], axes=[[1.0]], tol=1e-12, max_samples=129)
    service = _service(max_queries_per_step=7)
    rep = decode(service.handle(_top(0, 1, window=wide)))
    assert isinstance(rep, TopReply) and rep.window is not None and rep.window.converged
    assert rep.window.samples == 5  # y' = u is linear: the first fit (degree 4) converges
    assert service._used[RUN, 0] == 6
    err = decode(service.handle(_top(0, 1, window=wide)))  # 1 left: no room for a point and a window
    assert err.code == "budget" and "asks for 1 point and a window" in err.message
    assert isinstance(decode(service.handle(_top(0, 1))), TopReply)  # the last one
    # with less left than a fit wants, the window is fitted on what is left
    service = _service(max_queries_per_step=4)
    rep = decode(service.handle(_top(0, 1, window=wide)))
    assert isinstance(rep, TopReply) and rep.window is not None and rep.window.samples == 3
    assert service._used[RUN, 0] == 4


def test_a_window_wider_than_the_supplier_answers_is_refused():
    service = _service(max_window=0.5)
    ok = WindowSpec(center=[0.0], axes=[[0.5]], tol=1e-8, max_samples=17)
    assert isinstance(decode(service.handle(_top(0, window=ok))), TopReply)
    wide = WindowSpec(center=[0.0], axes=[[0.25], [-0.3]], tol=1e-8, max_samples=17)  # reaches 0.55 on u
    err = decode(service.handle(_step(0, window=wide)))
    assert isinstance(err, ErrorReply) and err.code == "budget" and service._sub.steps == 0
    assert "reaches 0.55 from its center on input 'u'" in err.message
    assert "half-width at most 0.5" in err.message and "--max-window" in err.message


@pytest.mark.parametrize(("budget", "problem"), [
    ({"max_queries_per_step": 0}, "--max-queries-per-step 0: must be at least 1"),
    ({"max_window": -1.0}, "--max-window -1.0: must be a positive number"),
    ({"max_window": float("nan")}, "--max-window nan: must be a positive number"),
])
def test_budget_flags_are_checked(budget, problem):
    assert any(p.startswith(problem) for p in QueryBudget(**budget).problems())


def _results(path):
    return np.array(read_results(path / "results.csv")[1])


def test_over_the_bus_the_coordinator_names_the_budget(procs: Processes, router, tmp_path):
    """Each case its own run: a budgeted service answers each state of a run within its budget once."""

    def serve(run: str) -> list[str]:
        procs.start(["serve", "services/paper_a.py:SubsystemA", "--name", "A", "--run", run, "--mode", "client",
                     "--connect", router, "--max-queries-per-step", "4", "--max-window", "0.5"], f"A-{run}")
        procs.start(["serve", "services/paper_b.py:SubsystemB", "--name", "B", "--run", run, "--mode", "client",
                     "--connect", router], f"B-{run}")
        return ["examples/paper/fig6a.toml", "--run", run, "--mode", "client", "--connect", router, "--no-plots",
                "--set", "run.t_end=3"]

    # A answers only within 0.5 of its last inputs, and the fast loop may move z by n * eps0 = 1: refused before
    # step 0, saying what to lower
    common = serve(RUN)
    proc = cosim("coordinate", *common, "--out", str(tmp_path / "far"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert ("subsystem.A: it answers y^(q) only within 0.5 of the inputs of the last step (its supplier's "
            "--max-window), and the coordinator's fast loop may move its input 'u' by 1 (n * eps0 = 1): lower "
            "coordinator.eps0 to 0.5") in proc.stderr

    # with eps0 = 0.5 its windows fit the box but not the budget (a fit takes 5 samples): queried exactly
    proc = cosim("coordinate", *common, "--set", "coordinator.eps0=0.5", "--out", str(tmp_path / "window"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert ("subsystem A: exact z-queries, no windows: a window takes 5 samples or more, and it answers 4 z-queries "
            "per step at most") in proc.stdout
    assert "subsystem B:" not in proc.stdout.split("z-query window")[1]

    # the run went past state 0: run again under the same run id, it is answered no more at states it passed
    proc = cosim("coordinate", *common, "--set", "coordinator.eps0=0.5", "--out", str(tmp_path / "again"))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert (f"z-query budget of state 0 used up: run {RUN!r} went past it to state 30 before; A answers each state "
            "of a run within its budget once") in json.loads((tmp_path / "again" / "summary.json").read_text())[
        "message"]

    # five fast iterations (n * eps0 = 0.5 with eps0 = 0.1) with the analytic Jacobian (one z-query more per
    # input) need 12: said before step 0, refused at step 0
    proc = cosim("coordinate", *serve(RUN + "-n5"), "--set", "coordinator.zquery=exact", "--set", "coordinator.n=5",
                 "--set", "coordinator.eps0=0.1", "--out", str(tmp_path / "n5"))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert ("subsystem A answers 4 z-queries per step at most, and a step with n = 5 fast iterations may ask for 12: "
            "if the run stops over budget, lower coordinator.n to 1") in proc.stdout
    summary = json.loads((tmp_path / "n5" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["subsystem"] == "A"
    assert "subsystem A refused the top request: z-query budget of state" in summary["message"]
    assert "answers at most 4 z-queries per step (its supplier's --max-queries-per-step" in summary["message"]

    # within the budget the run is the same as without one
    proc = cosim("coordinate", *serve(RUN + "-n1"), "--set", "coordinator.zquery=exact", "--set",
                 "coordinator.eps0=0.5", "--out", str(tmp_path / "n1"), "--stop-services")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    from cosim_bus.runtime.local import run_memory

    run_memory(paper_system("fig6a", "run.t_end=3", "coordinator.zquery=exact", "coordinator.eps0=0.5"),
               tmp_path / "memory")
    np.testing.assert_array_equal(_results(tmp_path / "n1"), _results(tmp_path / "memory"))
    for p in procs.procs[-2:]:
        assert p.wait(10) == 0
    assert "budget: at most 4 z-queries per step, windows of half-width at most 0.5" in procs.log(f"A-{RUN}-n1")


class WithJacobian(Affine):
    """Affine with its analytic Jacobian and a parameter (an initial state a coordinator could choose)."""

    def __init__(self, x0: float = 0.0) -> None:
        super().__init__()
        self.x = x0

    def describe(self) -> Description:
        return Description(inputs=["u", "w"], outputs={"y": 1})

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"y": u["u"] + u["w"]}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"y": {"u": 1.0, "w": 1.0}}


def _jac_service(**budget: float) -> SubsystemService:
    service = SubsystemService(WithJacobian, "A", run_id=RUN, budget=QueryBudget(**budget))
    assert decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A")))).kind == "description"
    return service


def test_the_budget_is_the_runs_a_describe_neither_resets_it_nor_changes_the_parameters():
    service = _jac_service(max_queries_per_step=3)
    top = encode(TopRequest(run_id=RUN, state=0, points=[[0.5, 0.0]] * 3))
    assert isinstance(decode(service.handle(top)), TopReply)  # 3 of 3 at state 0
    again = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    assert again.kind == "description"  # the same parameters: a resume
    assert decode(service.handle(top)).code == "budget"  # and state 0's count stays
    other = decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"x0": 5.0}))))
    assert isinstance(other, ErrorReply) and other.code == "parameters_changed"
    assert "a run's parameters are fixed" in other.message
    # a state more than a few steps back counts as used up (a restore to it gets no fresh budget)
    step = [encode(StepRequest(run_id=RUN, step=k, t=0.1 * k, dt=0.1, inputs=[1.0, 0.0])) for k in range(8)]
    for request in step:
        assert isinstance(decode(service.handle(request)), StepReply)
    service._state = 1  # as a restore to an old state would leave it
    err = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[1.0, 0.0]]))))
    assert err.code == "budget" and f"run {RUN!r} went past it" in err.message


def test_an_analytic_jacobian_counts_one_z_query_per_input():
    service = _jac_service(max_queries_per_step=5)
    with_j = encode(TopRequest(run_id=RUN, state=0, points=[[0.5, 0.0]], jacobian=True))
    assert isinstance(decode(service.handle(with_j)), TopReply)  # 1 + 2 inputs = 3 of 5
    err = decode(service.handle(with_j))
    assert err.code == "budget" and "1 point with the Jacobian (3 z-queries)" in err.message
    assert isinstance(decode(service.handle(encode(TopRequest(run_id=RUN, state=0, points=[[0.5, 0.0]] * 2)))),
                      TopReply)  # without it, 1 each: 5 of 5


def test_trial_inputs_and_window_centres_stay_near_the_inputs_of_the_last_step():
    service = _jac_service(max_window=0.5)
    step = encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[1.0, 2.0], points=[[1.4, 2.0]]))
    assert isinstance(decode(service.handle(step)), StepReply)  # within 0.5 of u = (1, 2)
    for point in ([1.6, 2.0], [1.0, 100.0]):
        err = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[point]))))
        assert isinstance(err, ErrorReply) and err.code == "budget" and "its value at the last step" in err.message
    window = WindowSpec(center=[50.0, 2.0], axes=[[0.25, 0.0]], tol=1e-8, max_samples=17)
    err = decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[1.0, 2.0]], window=window))))
    assert err.code == "budget" and "the trial input u = 50 lies 49 from 1" in err.message
    near = WindowSpec(center=[1.2, 2.0], axes=[[0.25, 0.0]], tol=1e-8, max_samples=17)
    assert isinstance(decode(service.handle(encode(TopRequest(run_id=RUN, state=1, points=[[1.0, 2.0]],
                                                              window=near)))), TopReply)

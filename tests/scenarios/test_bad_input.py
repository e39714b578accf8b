"""Wrong input: configuration errors before step 0, and run-time failures that keep every completed step.

The base system (index 2), LTI plants of ``services/lti.py``::

        z ──▶ A: yA' = -yA + u1 ──┐
        │                         ├── g = yA + yB = 0
        └──▶ B: yB' = -2 yB + u1 ─┘

Configuration errors (a ``ConfigError`` whose problems name the field) come from the file alone
(``parse_system``) or from the handshake, where the subsystems' ports and orders are known; either way
nothing has been stepped. Run-time failures use the misbehaving subsystems of ``faulty.py`` in place of A.
"""

from __future__ import annotations

import copy
import json
import math

import pytest

from cosim_bus.config import SystemFile, apply_overrides, load_system, parse_system
from cosim_bus.errors import ConfigError
from cosim_bus.runtime.local import memory_coordinator, run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT, SERVICES

LTI = f"{(SERVICES / 'lti.py').as_posix()}:LTI"
FAULTY = (ROOT / "tests" / "scenarios" / "faulty.py").as_posix()

BASE = {
    "run": {"dt": 0.1, "t_end": 1.0},
    "coordinator": {"lambda": 0.5, "n": 1, "eps0": 1.0},
    "subsystem": [
        {"name": "A", "source": LTI, "inputs": {"u1": "z"},
         "parameters": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "x0": [1.0]}},
        {"name": "B", "source": LTI, "inputs": {"u1": "z"},
         "parameters": {"A": [[-2.0]], "B": [[1.0]], "C": [[1.0]], "x0": [-0.5]}},
    ],
    "boundary": [{"name": "z", "initial": 0.0}],
    "constraint": [{"name": "g", "outputs": {"A.y1": 1.0, "B.y1": 1.0}}],
}


def base() -> dict:
    return copy.deepcopy(BASE)


def _problems(raw: dict, overrides=()) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_system(raw, overrides)
    return info.value.problems


def _one_problem_starting(problems: list[str], field: str) -> str:
    hits = [p for p in problems if p.startswith(field)]
    assert hits, f"no problem names {field!r}: {problems}"
    return hits[0]


def test_the_base_system_is_valid(tmp_path):
    summary = run_memory(SystemFile(parse_system(base())), tmp_path)
    assert summary.status == "completed" and summary.index == {"g": 2}


# -- errors in the file alone -------------------------------------------------------------------------
def _set(path: str, value):
    """A mutation of the raw dict: ``path`` is dotted, array entries by index."""
    def mutate(raw):
        *head, last = path.split(".")
        node = raw
        for part in head:
            node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
        node[last] = value
    return mutate


def _append(table: str, entry: dict):
    return lambda raw: raw[table].append(entry)


FILE_ERRORS = {
    # references
    "unknown subsystem in a constraint": (_set("constraint.0.outputs", {"A.y1": 1.0, "X.y1": 1.0}),
                                          "constraint.g.outputs", "no subsystem named 'X' (have: A, B)"),
    "unknown subsystem feeding an input": (_set("subsystem.1.inputs", {"u1": "X.y1"}),
                                           "subsystem.B.inputs.u1", "no subsystem named 'X'"),
    "not SUBSYSTEM.OUTPUT": (_set("constraint.0.outputs", {"Ay1": 1.0}),
                             "constraint.g.outputs", "is not SUBSYSTEM.OUTPUT"),
    "unknown boundary variable feeding an input": (_set("subsystem.0.inputs", {"u1": "w"}),
                                                   "subsystem.A.inputs.u1", "no boundary variable named 'w'"),
    "unknown boundary variable in a constraint": (_set("constraint.0.boundary", {"w": 1.0}),
                                                  "constraint.g.boundary", "no boundary variable named 'w'"),
    "gain count": (_set("subsystem.0.inputs", {"u1": {"from": ["z", "B.y1"], "gain": [1.0]}}),
                   "subsystem.A.inputs.u1", "'gain' has 1 entries for 2 sources"),
    "duplicate name": (_set("subsystem.1.name", "A"), "subsystem.A", "used by more than one"),
    "constraint without terms": (_set("constraint.0.outputs", {}), "constraint.g", "has no terms"),
    # counts
    "more constraints than boundary variables": (
        _append("constraint", {"name": "h", "outputs": {"A.y1": 1.0}}),
        "there are 1 [[boundary]] variables and 2 [[constraint]]", "one constraint per boundary variable"),
    "more boundary variables than constraints": (
        _append("boundary", {"name": "w"}), "there are 2 [[boundary]] variables and 1 [[constraint]]", ""),
    # values
    "dt zero": (_set("run.dt", 0.0), "run.dt", "greater than 0"),
    "dt negative": (_set("run.dt", -0.1), "run.dt", "greater than 0"),
    "t_end zero": (_set("run.t_end", 0.0), "run.t_end", "greater than 0"),
    "lambda zero": (_set("coordinator.lambda", 0.0), "coordinator.lambda", "greater than 0"),
    "lambda negative": (_set("coordinator.lambda", -0.5), "coordinator.lambda", "greater than 0"),
    "eps0 zero": (_set("coordinator.eps0", 0.0), "coordinator.eps0", "greater than 0"),
    "eps0 negative": (_set("coordinator.eps0", -1.0), "coordinator.eps0", "greater than 0"),
    "eps0 infinite": (_set("coordinator.eps0", math.inf), "coordinator.eps0", "finite number"),
    "n zero": (_set("coordinator.n", 0), "coordinator.n", "greater than or equal to 1"),
    "n negative": (_set("coordinator.n", -3), "coordinator.n", "greater than or equal to 1"),
    "n fractional": (_set("coordinator.n", 1.5), "coordinator.n", "valid integer (got 1.5)"),
    "lambda a string": (_set("coordinator.lambda", "fast"), "coordinator.lambda", "valid number"),
    "unknown jacobian mode": (_set("coordinator.jacobian", "exact"), "coordinator.jacobian",
                              "'auto' or 'fd'"),
    "NaN initial value": (_set("boundary.0.initial", math.nan), "boundary.z.initial", "finite number"),
    "bad name": (_set("boundary.0.name", "1z"), "boundary.1z.name",
                 "string should match pattern '^[A-Za-z_][A-Za-z0-9_-]{0,63}$' (got '1z')"),
    "missing source": (lambda raw: raw["subsystem"][0].pop("source"), "subsystem.A.source", "required"),
    "missing run": (lambda raw: raw.pop("run"), "run", "required, but missing"),
    # unknown keys, each with what is allowed there
    "unknown top-level key": (_set("solver", "rk4"), "solver", "unknown key; allowed here: title, ssp, run,"),
    "unknown run key": (_set("run.t_stop", 1.0), "run.t_stop", "unknown key; allowed here: dt, t_end, tol"),
    "unknown coordinator key": (_set("coordinator.epsilon", 1.0), "coordinator.epsilon",
                                "unknown key; allowed here: lambda, n, eps0,"),
    "unknown subsystem key": (_set("subsystem.1.param", {}), "subsystem.B.param",
                              "unknown key; allowed here: name, source, parameters, inputs"),
    "unknown boundary key": (_set("boundary.0.init", 1.0), "boundary.z.init",
                             "unknown key; allowed here: name, initial, unit"),
    "unknown constraint key": (_set("constraint.0.outputz", {}), "constraint.g.outputz",
                               "unknown key; allowed here: name, b0, outputs, boundary"),
    "unknown input-link key": (_set("subsystem.0.inputs", {"u1": {"from": "z", "gian": 2.0}}),
                               "subsystem.A.inputs.u1.gian", "unknown key; allowed here: from, gain, offset"),
    "bad input-link value": (_set("subsystem.0.inputs", {"u1": {"from": "z", "gain": "two"}}),
                             "subsystem.A.inputs.u1.gain", "valid number"),
}


@pytest.mark.parametrize(("mutate", "field", "text"), FILE_ERRORS.values(), ids=FILE_ERRORS.keys())
def test_file_errors_name_the_field(mutate, field, text):
    raw = base()
    mutate(raw)
    problem = _one_problem_starting(_problems(raw), field)
    assert text in problem


def test_a_union_reports_only_the_shape_that_was_written():
    """``u1 = { from = "z", gian = 2 }`` is a table: no noise about strings, no wrong list of keys."""
    raw = base()
    raw["subsystem"][0]["inputs"] = {"u1": {"from": "z", "gian": 2.0}}
    assert _problems(raw) == ["subsystem.A.inputs.u1.gian: unknown key; allowed here: from, gain, offset"]


def test_every_problem_is_listed_at_once():
    raw = base()
    raw["run"]["dt"] = -1.0
    raw["coordinator"]["eps0"] = 0.0
    raw["boundary"][0]["colour"] = "red"
    problems = _problems(raw)
    for field in ("run.dt", "coordinator.eps0", "boundary.z.colour"):
        _one_problem_starting(problems, field)
    assert "3 problems" in str(ConfigError(problems))


def test_a_file_error_names_the_file(tmp_path):
    path = tmp_path / "system.toml"
    path.write_text('[run]\ndt = 0.1\nt_end = 1.0\n[[subsystem]]\nname = "A"\nsource = "x:Y"\ncolour = 1\n',
                    encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)
    _one_problem_starting(info.value.problems, "subsystem.A.colour")


def test_not_toml_and_missing_file(tmp_path):
    path = tmp_path / "system.toml"
    path.write_text("[run\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_system(path)
    with pytest.raises(ConfigError, match="does not exist"):
        load_system(tmp_path / "nope.toml")


# -- --set overrides ----------------------------------------------------------------------------------
def test_override_a_scalar():
    config = parse_system(base(), ["run.t_end=2", "coordinator.n=10", "coordinator.lambda=0.25"])
    assert config.run.t_end == 2.0 and config.run.steps == 20
    assert config.coordinator.n == 10 and config.coordinator.lam == 0.25


def test_override_array_entries_by_name_and_by_position():
    config = parse_system(base(), ["boundary.z.initial=10", "subsystem.B.parameters.x0=[2.5]",
                                   "constraint.0.b0=-1.5"])
    assert config.boundaries[0].initial == 10.0
    assert config.subsystem("B").parameters["x0"] == [2.5]
    assert config.subsystem("A").parameters["x0"] == [1.0]  # the other entry is untouched
    assert config.constraints[0].b0 == -1.5


def test_override_with_a_bare_string():
    raw = base()
    assert apply_overrides(raw, ["subsystem.A.parameters.integrator=rk4",
                                 'subsystem.B.parameters.integrator="heun"']) == []
    assert raw["subsystem"][0]["parameters"]["integrator"] == "rk4"
    assert raw["subsystem"][1]["parameters"]["integrator"] == "heun"
    config = parse_system(raw)
    assert config.subsystem("A").parameters["integrator"] == "rk4"


def test_override_of_an_unknown_entry_name():
    problems = _problems(base(), ["boundary.w.initial=1"])
    assert problems == ["--set boundary.w.initial: no [[boundary]] named 'w' (have: z)"]
    problems = _problems(base(), ["subsystem.C.parameters.x0=[1.0]"])
    assert problems == ["--set subsystem.C.parameters.x0: no [[subsystem]] named 'C' (have: A, B)"]


@pytest.mark.parametrize(
    ("override", "text"),
    [
        ("run.t_end", "expected TABLE.KEY=VALUE"),
        ("t_end=3", "expected TABLE.KEY=VALUE"),
        ("run..dt=3", "expected TABLE.KEY=VALUE"),
        ("run.dt.x=1", "run.dt is not a table"),
        ("run.dt.x.y=1", "run.dt is a value, not a table"),
        ("subsystem.A.parameters=3", "is a table; set one of its keys instead"),
        ("subsystem.A=3", "is not a table"),
    ],
)
def test_malformed_overrides(override, text):
    problems = _problems(base(), [override])
    assert len(problems) == 1 and text in problems[0]
    assert override.partition("=")[0] in problems[0]


def test_overrides_are_validated_like_the_file():
    problems = _problems(base(), ["run.t_stop=3", "coordinator.eps0=-1", "run.dt=0.3"])
    _one_problem_starting(problems, "run.t_stop: unknown key")
    _one_problem_starting(problems, "coordinator.eps0")
    problems = _problems(base(), ["run.dt=-0.3"])
    _one_problem_starting(problems, "run.dt")
    # 1.0 is not a multiple of 0.3: the last step is shorter; below dt: one step, of t_end
    assert parse_system(base(), ["run.dt=0.3"]).run.steps == 4
    assert parse_system(base(), ["run.t_end=0.05"]).run.steps == 1


def test_override_of_an_array_the_file_lacks():
    raw = base()
    del raw["constraint"]
    assert apply_overrides(raw, ["constraint.g.b0=1"]) == ["--set constraint.g.b0: the file has no "
                                                           "[[constraint]] entries"]


# -- errors the handshake finds (ports, orders, parameters) -------------------------------------------
def index3_with_a_direct_output() -> dict:
    """A and B: y'' depends on z (q = 2), so g = yA + yB + yC has index 3; C: yC = xC + yA (q = 0).

    C is fed by A's output, not by z, so its q = 0 does not lower the index; but it exposes no y', y''.
    """
    raw = base()
    second = {"A": [[0.0, 1.0], [-1.0, -1.0]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]], "x0": [1.0, 0.0]}
    raw["subsystem"][0]["parameters"] = second
    raw["subsystem"][1]["parameters"] = dict(second, x0=[-1.0, 0.0])
    raw["subsystem"].append({"name": "C", "source": LTI, "inputs": {"u1": "A.y1"},
                             "parameters": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[1.0]]}})
    raw["constraint"][0]["outputs"]["C.y1"] = 1.0
    return raw


def _undriven_constraint(raw: dict) -> None:
    """B is fed by A's output instead of z, and the constraint uses B alone: z cannot reach g."""
    raw["subsystem"][1]["inputs"] = {"u1": "A.y1"}
    raw["constraint"][0]["outputs"] = {"B.y1": 1.0}


HANDSHAKE_ERRORS = {
    "unknown output port": (_set("constraint.0.outputs", {"A.y1": 1.0, "B.w": 1.0}), "constraint.g.outputs",
                            "subsystem B has no output 'w' (outputs: y1)"),
    "unknown input port": (_set("subsystem.0.inputs", {"u1": "z", "v": "z"}), "subsystem.A.inputs.v",
                           "A has no input 'v' (inputs: u1)"),
    "unconnected input": (_set("subsystem.0.inputs", {}), "subsystem.A.inputs.u1",
                          "input 'u1' is not connected"),
    "unknown parameter": (_set("subsystem.1.parameters.colour", "red"), "subsystem.B.parameters",
                          "unknown parameter 'colour'; LTI accepts: A, B, C, D, x0"),
    "bad parameter value": (_set("subsystem.1.parameters.x0", [1.0, 2.0]), "subsystem.B.parameters",
                            "x0 must hold 1 values"),
    "unknown class": (_set("subsystem.1.source", LTI.replace(":LTI", ":Nope")), "subsystem.B.source",
                      "has no class 'Nope'"),
    "missing file": (_set("subsystem.1.source", "no/such/file.py:LTI"), "subsystem.B.source",
                     "does not exist"),
    "constraint on undriven outputs only": (_undriven_constraint, "constraint.g",
                                            "depends on no boundary variable"),
}


def _handshake_problems(raw: dict, tmp_path) -> list[str]:
    """The problems of a system that only the handshake can find; checks nothing ran."""
    system = SystemFile(parse_system(raw), tmp_path / "system.toml")
    with pytest.raises(ConfigError) as info:
        run_memory(system, tmp_path / "run")
    assert not (tmp_path / "run").exists()  # raised before anything was written
    return info.value.problems


def _assert_only_described(raw: dict) -> None:
    """Before the error, every service answered the describe request and nothing else."""
    co = memory_coordinator(SystemFile(parse_system(raw)))
    with pytest.raises(ConfigError):
        co.handshake()
    for service in co.transport.services.values():
        assert service.served == 1 and service._state == 0


@pytest.mark.parametrize(("mutate", "field", "text"), HANDSHAKE_ERRORS.values(), ids=HANDSHAKE_ERRORS.keys())
def test_handshake_errors_name_the_field(mutate, field, text, tmp_path):
    raw = base()
    mutate(raw)
    assert text in _one_problem_starting(_handshake_problems(raw, tmp_path), field)
    if not field.endswith(".source"):  # (a source that cannot be loaded has no service to ask)
        _assert_only_described(raw)


def test_an_output_of_too_low_order_for_the_index(tmp_path):
    problems = _handshake_problems(index3_with_a_direct_output(), tmp_path)
    _assert_only_described(index3_with_a_direct_output())
    problem = _one_problem_starting(problems, "constraint.g")
    assert "has index 3 and needs C.y1 up to derivative 2" in problem
    assert "relative order is 0" in problem
    # without C the same system is a valid index-3 system
    raw = index3_with_a_direct_output()
    raw["subsystem"].pop()
    del raw["constraint"][0]["outputs"]["C.y1"]
    assert run_memory(SystemFile(parse_system(raw)), tmp_path / "ok").index == {"g": 3}


# -- run-time failures --------------------------------------------------------------------------------
def faulty(cls: str, parameters: dict, alone: bool = False, z0: float = 0.0, **coordinator) -> SystemFile:
    """The base system with A replaced by a misbehaving subsystem of faulty.py (same q = 1).

    With ``alone`` the constraint is g = yBad only, so ds/dz comes from Bad alone.
    """
    raw = base()
    raw["subsystem"][0] = {"name": "Bad", "source": f"{FAULTY}:{cls}", "parameters": parameters,
                           "inputs": {"u": "z"}}
    raw["constraint"][0]["outputs"] = {"Bad.y": 1.0} if alone else {"Bad.y": 1.0, "B.y1": 1.0}
    raw["boundary"][0]["initial"] = z0
    raw["run"]["t_end"] = 2.0
    raw["coordinator"].update(coordinator)
    return SystemFile(parse_system(raw))


def _raises_at_start(**coordinator) -> SystemFile:
    return faulty("RaisesOnLargeInput", {"limit": 1.0}, z0=5.0, **coordinator)  # |u| = |z0| = 5 > 1


FAILURES = {
    # derivatives() gives NaN at the state after step 5: step 5 cannot be completed
    "nan": (lambda **co: faulty("NaNAfter", {"after": 5}, **co), "diverged", 5, "non-finite"),
    # y' stops depending on u after step 3: J = ds/dz = 0
    "singular": (lambda **co: faulty("FlatAfter", {"after": 3}, alone=True, **co), "failed", 3,
                 "Jacobian ds/dz is zero"),
    # x = 10^(k+1) after step k and s(z_k) = x / 2 + z_k: past 1e4 at step 4
    "explodes": (lambda **co: faulty("Exploding", {"growth": 10.0}, s_limit=1e4, **co), "diverged", 4,
                 "exceeds the bound 10000"),
    # the supplier's step() raises at the first step
    "raises": (_raises_at_start, "failed", 0, "RaisesOnLargeInput raised RuntimeError"),
}

@pytest.mark.parametrize(
    ("make", "status", "step", "text", "zquery"),
    [pytest.param(*case, zquery, id=f"{name}-{zquery}")
     for name, case in FAILURES.items() for zquery in ("exact", "window")],
)
def test_run_time_failure_keeps_every_completed_step(make, status, step, text, zquery, tmp_path):
    summary = run_memory(make(zquery=zquery), tmp_path)
    assert summary.status == status, summary.message
    assert summary.failed_step == step
    assert summary.steps == step and summary.steps_planned == 20
    assert not summary.converged
    assert f"at step {step} (t = {step * 0.1:.6g} s)" in summary.message
    assert text in summary.message
    # results.csv holds t = 0 and every completed step, nothing after
    _header, rows = read_results(tmp_path / "results.csv")
    assert len(rows) == step + 1
    assert [r[0] for r in rows] == pytest.approx([k * 0.1 for k in range(step + 1)], abs=1e-12)
    assert all(math.isfinite(v) for r in rows for v in r[1:-1])
    on_disk = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert on_disk["status"] == status and on_disk["failed_step"] == step and on_disk["steps"] == step



@pytest.mark.parametrize(
    ("make", "status"),
    [
        pytest.param(lambda: faulty("NaNAfter", {"after": 5}), "diverged", id="nan"),
        pytest.param(_raises_at_start, "failed", id="raises"),
        pytest.param(lambda: faulty("NaNAfter", {"after": -1}), "diverged", id="nan-at-start"),
        pytest.param(lambda: faulty("FlatAfter", {"after": 3}, alone=True, zquery="exact"), "failed",
                     id="singular"),
        # the window form with one boundary variable runs its fast loop on floats: the same culprit
        pytest.param(lambda: faulty("FlatAfter", {"after": 3}, alone=True, zquery="window"), "failed",
                     id="singular-window"),
        pytest.param(lambda: faulty("Exploding", {"growth": 10.0}, s_limit=1e4), "diverged", id="explodes"),
    ],
)
def test_run_time_failure_names_the_subsystem(make, status, tmp_path):
    summary = run_memory(make(), tmp_path)
    assert summary.status == status
    assert summary.subsystem == "Bad"
    assert "subsystem Bad" in summary.message


def test_nan_message_names_the_output_and_gives_no_tuning_advice(tmp_path):
    summary = run_memory(faulty("NaNAfter", {"after": 5}), tmp_path)
    assert "subsystem Bad returned a non-finite value in outputs and their derivatives: y = nan" in summary.message
    assert "Eq. 50" not in summary.message  # a supplier's NaN is not a tuning problem
    summary = run_memory(faulty("Exploding", {"growth": 10.0}, s_limit=1e4), tmp_path / "x")
    assert "Eq. 50" in summary.message and "largest share comes from subsystem Bad" in summary.message


def test_expected_orders_are_checked_before_step_0(tmp_path):
    from cosim_bus.runtime.local import memory_coordinator

    from ..conftest import paper_system

    ok = paper_system("fig6a", "subsystem.A.orders.y=2")
    assert memory_coordinator(ok).handshake().index.tolist() == [3]
    with pytest.raises(ConfigError) as err:
        memory_coordinator(paper_system("fig6a", "subsystem.B.orders.y=1", "subsystem.B.orders.w=0")).handshake()
    text = str(err.value)
    assert "subsystem.B.orders.y: the system file expects relative order 1, but B describes 2" in text
    assert "subsystem.B.orders.w: B has no output 'w' (outputs: y)" in text

"""Malformed system files and command lines: one error each, listing every problem found.

Field errors (wrong types, unknown keys, out-of-range values) and cross-table errors (unknown references,
counts) are found in one pass, with the overrides that could not be applied; a problem that only follows
from another one (a reference to an entry whose name is wrong) is not listed twice.
"""

from __future__ import annotations

import copy

import pytest

from cosim_bus.cli import main
from cosim_bus.config import parse_system
from cosim_bus.errors import ConfigError

from ..bus.conftest import ROOT, cosim

GOOD = {
    "run": {"dt": 0.1, "t_end": 1.0},
    "subsystem": [
        {"name": "A", "source": "services/paper_a.py:SubsystemA", "inputs": {"u": "z"}},
        {"name": "B", "source": "services/paper_b.py:SubsystemB", "inputs": {"u": "z"}},
    ],
    "boundary": [{"name": "z", "initial": 1.0}],
    "constraint": [{"name": "g", "outputs": {"A.y": 1.0, "B.y": 1.0}}],
}


def _problems(raw: dict, overrides: tuple[str, ...] = ()) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_system(copy.deepcopy(raw), overrides)
    return info.value.problems


def test_field_and_cross_table_problems_together():
    raw = copy.deepcopy(GOOD)
    raw["coordinator"] = {"lambda": "fast"}
    raw["subsystem"][0]["colour"] = 3                       # unknown key
    raw["subsystem"][0]["inputs"] = {"u": "zz"}             # no such boundary variable
    raw["boundary"][0]["initial"] = "one"                   # not a number
    raw["constraint"][0]["outputs"] = {"A.y": 1.0, "C.y": 1.0}  # no subsystem C
    problems = _problems(raw, ("nonsense", "subsystem.D.parameters.x=1"))
    assert problems == [
        "--set 'nonsense': expected TABLE.KEY=VALUE, e.g. --set run.t_end=100",
        "--set subsystem.D.parameters.x: no [[subsystem]] named 'D' (have: A, B)",
        "coordinator.lambda: input should be a valid number (got 'fast')",  # a string is not a number
        "subsystem.A.colour: unknown key; allowed here: " + problems[3].split("allowed here: ")[1],
        "boundary.z.initial: expected a number or 'consistent' (got 'one')",
        "subsystem.A.inputs.u: no boundary variable named 'zz' (have: z); name a [[boundary]] or an output as "
        "SUBSYSTEM.OUTPUT",
        "constraint.g.outputs: no subsystem named 'C' (have: A, B)",
    ]


def test_a_problem_that_follows_from_another_is_listed_once():
    raw = copy.deepcopy(GOOD)
    raw["boundary"][0]["name"] = "z z"        # a wrong name: the references to z would only repeat it
    raw["run"]["dt"] = -0.1                   # [run] is wrong: the time grid is not checked on top
    raw["subsystem"][1]["inputs"] = {"u": {"from": "z", "gain": "x"}}
    problems = _problems(raw)
    assert len(problems) == 3, problems
    assert problems[0] == "run.dt: input should be greater than 0 (got -0.1)"
    assert problems[1] == "subsystem.B.inputs.u.gain: input should be a valid number (got 'x')"
    assert problems[2].startswith("boundary.z z.name: string should match pattern")


def test_cross_table_problems_alone_are_still_listed_together():
    raw = copy.deepcopy(GOOD)
    raw["constraint"].append({"name": "h", "outputs": {"A.q": 1.0, "X.y": 2.0}})
    raw["run"]["t_end"] = 1.05  # not a multiple of dt: no problem, the last step lands on it
    problems = _problems(raw)
    assert "constraint.h.outputs: no subsystem named 'X' (have: A, B)" in problems
    assert any(p.startswith("there are 1 [[boundary]] variables and 2 [[constraint]] rows") for p in problems)
    assert not any(p.startswith("run.t_end") for p in problems)


def test_command_line_and_file_problems_in_one_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    bad = tmp_path / "bad.toml"
    bad.write_text('[run]\ndt = 0.1\nt_end = 1.0\n[[subsystem]]\nname = "A"\nsource = "x.py:A"\n'
                   'inputs = { u = "z" }\n')
    code = main(["coordinate", str(bad), "--run", "a b", "--wait", "-1", "--timeout", "0", "--connect", "nowhere",
                 "--set", "coordinator.n=0"])
    assert code == 2
    err = capsys.readouterr().err
    assert "7 problems:" in err, err
    for line in ("--run: run id 'a b' may hold only letters, digits",
                 "--wait -1: must be a number of seconds >= 0",
                 "--timeout 0: must be a number of seconds > 0",
                 "--connect 'nowhere': expected PROTOCOL/HOST:PORT",
                 f"{bad}: coordinator.n: input should be greater than or equal to 1 (got 0)",
                 f"{bad}: subsystem.A.inputs.u: no boundary variable named 'z'",
                 f"{bad}: no [[boundary]] variable: declare at least one"):
        assert line in err, (line, err)


def test_serve_arguments_give_one_error_and_no_traceback():
    proc = cosim("serve", "services/paper_a.py:SubsystemA", "--name", "A/1", "--run", "x y",
                 "--max-queries-per-step", "0", "--max-window", "0", "--connect", "tcp/127.0.0.1:1")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("cosim: configuration error: 4 problems:")
    assert "--name: subsystem name 'A/1' may hold only" in proc.stderr

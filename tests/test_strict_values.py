"""Values are what they say they are: the arguments of ``cosim_bus.simulate`` are checked before anything starts,
a system file's numbers are numbers (a string is not one, a boolean is not an integer), and so are the values a
supplier's subsystem returns and the numbers of a message on the wire."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import msgpack
import pytest

import cosim_bus
from cosim_bus import ConfigError
from cosim_bus.config import load_system, parse_system
from cosim_bus.errors import ProtocolError
from cosim_bus.protocol import DescribeRequest, ErrorReply, decode, encode
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.service import SubsystemService

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ROOT / "services"
FIG6A = ROOT / "examples" / "paper" / "fig6a.toml"


def _fig6a() -> dict:
    raw = tomllib.loads(FIG6A.read_text().replace("../../services/", f"{SERVICES}/"))
    raw["run"]["t_end"] = 0.5
    return raw


# -- the arguments of simulate -----------------------------------------------------------------------------

BAD_ARGUMENTS = {
    "timeout nan": ({"timeout": math.nan}, "timeout: expected a finite number of seconds > 0, got nan"),
    "timeout zero": ({"timeout": 0}, "timeout: expected a finite number of seconds > 0, got 0"),
    "timeout a boolean": ({"timeout": True}, "timeout: expected a finite number of seconds > 0, got True"),
    "wait a string": ({"wait": "x"}, "wait: expected a finite number of seconds >= 0, got 'x'"),
    "wait negative": ({"wait": -1}, "wait: expected a finite number of seconds >= 0, got -1"),
    "wait infinite": ({"wait": math.inf}, "wait: expected a finite number of seconds >= 0, got inf"),
    "overrides a number": ({"overrides": 5}, "overrides: expected a 'TABLE.KEY=VALUE' string or a list of them, "
                                             "e.g. ['run.t_end=30'], got 5"),
    "overrides bytes": ({"overrides": b"run.dt=0.1"}, "overrides: expected a 'TABLE.KEY=VALUE' string or a list of "
                                                      "them, e.g. ['run.t_end=30'], got b'run.dt=0.1'"),
    "an override not a string": ({"overrides": ["run.t_end=1", 3]},
                                 "overrides[1]: expected a 'TABLE.KEY=VALUE' string, got 3"),
    "transport": ({"transport": "tcp"}, "transport: expected 'memory' or 'zenoh', got 'tcp'"),
    "out a number": ({"out": 5}, "out: expected the path of a directory (str or os.PathLike) or None, got 5"),
}


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
@pytest.mark.parametrize(("kwargs", "problem"), BAD_ARGUMENTS.values(), ids=BAD_ARGUMENTS.keys())
def test_a_wrong_argument_is_a_config_error_naming_it_before_anything_starts(tmp_path, transport, kwargs, problem):
    kwargs = {"transport": transport, "out": tmp_path / "out", **kwargs}
    with pytest.raises(ConfigError) as info:
        cosim_bus.simulate(FIG6A, **kwargs)
    assert info.value.problems == [problem]
    assert not (tmp_path / "out").exists()  # nothing started: no results folder claimed, no service


def test_every_wrong_argument_is_listed_with_the_system_files_problems(tmp_path):
    with pytest.raises(ConfigError) as info:
        cosim_bus.simulate(FIG6A, wait=-1, timeout=math.nan, overrides=['run.dt="0.1"'], out=tmp_path / "out")
    assert info.value.problems == [
        "wait: expected a finite number of seconds >= 0, got -1",
        "timeout: expected a finite number of seconds > 0, got nan",
        f"{FIG6A}: run.dt: input should be a valid number (got '0.1')",
    ]
    with pytest.raises(ConfigError) as info:
        cosim_bus.simulate(5, wait=-1)  # type: ignore[arg-type]
    assert info.value.problems == ["system: expected a path to a system file or a dict, got 5",
                                   "wait: expected a finite number of seconds >= 0, got -1"]


def test_right_arguments_of_every_kind_run(tmp_path):
    import numpy as np

    result = cosim_bus.simulate(_fig6a(), overrides="run.t_end=0.3", wait=0, timeout=np.float32(1.5))
    assert result.status == "completed" and len(result) == 4
    result = cosim_bus.simulate(FIG6A, overrides=("run.t_end=0.2",), out=str(tmp_path / "out"), wait=1.0, timeout=1)
    assert result.status == "completed" and len(result) == 3


# -- a system file's values ------------------------------------------------------------------------------

def _problems(raw: dict, overrides: tuple[str, ...] = ()) -> list[str]:
    with pytest.raises(ConfigError) as info:
        parse_system(copy.deepcopy(raw), overrides)
    return info.value.problems


STRICT = {
    "dt a string": ("run", "dt", "0.1", "run.dt: input should be a valid number (got '0.1')"),
    "t_end a boolean": ("run", "t_end", True, "run.t_end: input should be a valid number (got True)"),
    "n a boolean": ("coordinator", "n", True, "coordinator.n: input should be a valid integer (got True)"),
    "n a float": ("coordinator", "n", 2.0, "coordinator.n: input should be a valid integer (got 2.0)"),
    "lambda a string": ("coordinator", "lambda", "0.5", "coordinator.lambda: input should be a valid number "
                                                        "(got '0.5')"),
    "window_max_samples a string": ("coordinator", "window_max_samples", "64", "coordinator.window_max_samples: "
                                    "input should be a valid integer (got '64')"),
}


@pytest.mark.parametrize(("table", "key", "value", "problem"), STRICT.values(), ids=STRICT.keys())
def test_a_value_of_another_type_is_refused_naming_the_key(table, key, value, problem):
    raw = _fig6a()
    raw.setdefault(table, {})[key] = value
    assert _problems(raw) == [problem]


def test_values_inside_the_tables_are_strict_too():
    raw = _fig6a()
    raw["boundary"][0]["initial"] = "1.0"
    raw["constraint"][0]["b0"] = False
    raw["subsystem"][0]["orders"] = {"y": 2.0}
    raw["subsystem"][1]["inputs"] = {"u": {"from": "z", "gain": "-1"}}
    assert _problems(raw) == [
        "subsystem.A.orders.y: input should be a valid integer (got 2.0)",
        "subsystem.B.inputs.u.gain: input should be a valid number (got '-1')",
        "boundary.z.initial: expected a number or 'consistent' (got '1.0')",
        "constraint.g.b0: input should be a valid number (got False)",
    ]


def test_a_bond_sign_is_the_integer_1_or_minus_1():
    from tests.junctions.systems import scalar_node

    raw = scalar_node()
    junction, bond = raw["junction"][0], raw["junction"][0]["bond"][0]
    for value in (True, 1.0):  # equal to 1, and so matched by a literal 1 without the check
        bond["sign"] = value
        assert _problems(raw) == [f"junction.{junction['name']}.bond.{bond['subsystem']}.sign: expected the integer "
                                  f"1 or -1 (got {value!r})"]


def test_an_integer_stands_for_a_float_and_set_values_are_toml():
    raw = _fig6a()
    raw["run"]["t_end"] = 1
    config = parse_system(copy.deepcopy(raw), ("run.dt=0.1", "coordinator.n=2", "coordinator.lambda=1"))
    assert config.run.t_end == 1.0 and isinstance(config.run.t_end, float)
    assert config.coordinator.lam == 1.0 and isinstance(config.coordinator.lam, float)
    assert config.run.dt == 0.1 and config.coordinator.n == 2
    assert _problems(raw, ('run.dt="0.1"',)) == ["run.dt: input should be a valid number (got '0.1')"]


def test_every_example_loads_under_strict_validation():
    files = sorted((ROOT / "examples").rglob("*.toml"))
    assert files
    for path in files:
        if "[run]" in path.read_text():  # a system file (not a tool's configuration)
            load_system(path)


def test_a_grid_too_fine_to_count_is_refused_naming_t_end_and_dt():
    assert _problems(_fig6a(), ("run.dt=1e-300", "run.t_end=1e300", "run.output_interval=1e300")) == [
        "run.t_end / run.dt: 1e+300 s / 1e-300 s is more than 1e9 steps; increase dt or shorten t_end"]


# -- what a supplier's subsystem returns -----------------------------------------------------------------

SUPPLIER = f'''import sys
sys.path.insert(0, {str(SERVICES)!r})
from paper_b import SubsystemB


class StringDerivatives(SubsystemB):
    def derivatives(self):
        return {{"y": ["1.0", 2.0]}}


class LateStrings(SubsystemB):
    calls = 0

    def derivatives(self):
        self.calls += 1
        return {{"y": ["1.0", 2.0]}} if self.calls > 2 else super().derivatives()


class BooleanTop(SubsystemB):
    def top(self, u):
        return {{"y": True}}


class StringJacobian(SubsystemB):
    def top_jacobian(self, u):
        return {{"y": {{"u": "1"}}}}


class NumpyValues(SubsystemB):
    def derivatives(self):
        import numpy as np
        return {{"y": np.array(super().derivatives()["y"], dtype=np.float32)}}

    def top(self, u):
        import numpy as np
        return {{"y": np.asarray(super().top(u)["y"])}}  # a 0-d array
'''


@pytest.fixture
def suppliers(tmp_path) -> Path:
    path = tmp_path / "suppliers.py"
    path.write_text(SUPPLIER)
    return path


def _with_b(suppliers: Path, cls: str, **coordinator) -> dict:
    raw = _fig6a()
    raw["subsystem"][1]["source"] = f"{suppliers}:{cls}"
    raw["coordinator"].update(coordinator)
    return raw


def test_a_string_from_derivatives_is_refused_by_the_service_naming_the_method_and_the_output(suppliers):
    service = SubsystemService(load_class(f"{suppliers}:StringDerivatives", suppliers.parent), "B")
    reply = decode(service.handle(encode(DescribeRequest(run_id="r", subsystem="B", parameters={}))))
    assert isinstance(reply, ErrorReply) and reply.subsystem == "B" and reply.code == "bad_values"
    assert reply.message == ("derivatives() returned '1.0' (a str) for output 'y' at index 0; the values must be "
                             "numbers (int or float), not strings or booleans (contract rule 7)")


def test_a_string_from_derivatives_at_describe_is_a_config_error_naming_the_subsystem(suppliers):
    with pytest.raises(ConfigError) as info:
        cosim_bus.simulate(_with_b(suppliers, "StringDerivatives"))
    assert info.value.problems == [
        "subsystem.B.source: derivatives() returned '1.0' (a str) for output 'y' at index 0; the values must be "
        "numbers (int or float), not strings or booleans (contract rule 7)"]


@pytest.mark.parametrize(("cls", "coordinator", "message"), [
    ("LateStrings", {}, "failed at step 1 (t = 0.1 s): subsystem B refused the step request: derivatives() returned "
                        "'1.0' (a str) for output 'y' at index 0"),
    ("BooleanTop", {}, "failed at step 0 (t = 0 s): subsystem B refused the top request: top() returned True "
                       "(a bool) for output 'y'"),
    ("StringJacobian", {"zquery": "exact"}, "failed at step 0 (t = 0 s): subsystem B refused the step request: "
                                            "top_jacobian() returned '1' (a str) for output 'y', by input 'u'"),
])
def test_a_value_that_is_not_a_number_ends_the_run_naming_the_subsystem_method_and_output(suppliers, cls,
                                                                                           coordinator, message):
    result = cosim_bus.simulate(_with_b(suppliers, cls, **coordinator))
    assert result.status == "failed"
    assert result.summary.message.startswith(message), result.summary.message


def test_numpy_numbers_are_numbers(suppliers):
    plain = cosim_bus.simulate(_fig6a())
    result = cosim_bus.simulate(_with_b(suppliers, "NumpyValues"))
    assert result.status == "completed"
    assert result["B.y"][-1] == pytest.approx(plain["B.y"][-1], rel=1e-6)  # float32 derivatives


# -- numbers on the wire ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("fields", "where"), [
    ({"derivatives": [["1.0", 2.0]]}, "stepped.derivatives.0.0"),
    ({"derivatives": [[True, 2.0]]}, "stepped.derivatives.0.0"),
    ({"top": [["0.5"]]}, "stepped.top.0.0"),
    ({"step": 1.0}, "stepped.step"),
])
def test_a_reply_whose_numbers_are_not_numbers_is_refused(fields, where):
    reply = {"protocol": cosim_bus.PROTOCOL_VERSION, "run_id": "r", "kind": "stepped", "subsystem": "B", "step": 0,
             "attempt": 0, "derivatives": [[1.0, 2.0]], "top": [[0.5]], "jacobian": [], "window": None, **fields}
    with pytest.raises(ProtocolError) as info:
        decode(msgpack.packb(reply, use_bin_type=True))
    assert info.value.code == "schema" and where in str(info.value)

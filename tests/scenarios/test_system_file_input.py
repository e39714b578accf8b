"""System files that cannot be read or whose values cannot be sent: exit 2 before anything starts.

Each case goes through the real command line (``python -m cosim_bus.cli run FILE --transport memory``)
with a file written into ``tmp_path``: the error names the file and the key, there is no traceback, and
nothing ran (no output directory, no results.csv). The bounds are those of ``cosim_bus.config``: a file of
at most 16 MiB of UTF-8, values nested at most 32 levels, parameters that are finite and msgpack-clean,
at most 100,000 values per subsystem.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from cosim_bus.config import MAX_DEPTH, MAX_FILE_BYTES, MAX_PARAMETER_VALUES, load_system, parse_system
from cosim_bus.errors import ConfigError
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT, SERVICES

PAPER_A = f"{(SERVICES / 'paper_a.py').as_posix()}:SubsystemA"
PAPER_B = f"{(SERVICES / 'paper_b.py').as_posix()}:SubsystemB"


def system_text(parameters_a: str = 'fct = "tan", x0 = [1.0, 1.0, 1.0], integrator = "euler"',
                head: str = "", boundary: str = "initial = 1.0") -> str:
    """The paper's Fig. 6 (a) system, with subsystem A's inline parameters as given."""
    return f"""{head}
[run]
dt = 0.1
t_end = 1.0

[[subsystem]]
name = "A"
source = "{PAPER_A}"
parameters = {{ {parameters_a} }}
inputs = {{ u = "z" }}

[[subsystem]]
name = "B"
source = "{PAPER_B}"
parameters = {{ x0 = [-1.0, -1.0, -1.0], integrator = "euler" }}
inputs = {{ u = "z" }}

[[boundary]]
name = "z"
{boundary}

[[constraint]]
name = "g"
outputs = {{ "A.y" = 1.0, "B.y" = 1.0 }}
"""


def run(system: Path | str, out: Path, *args: str, command: str = "run") -> subprocess.CompletedProcess[str]:
    extra = ["--transport", "memory", "--out", str(out), "--no-plots"] if command == "run" else []
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", command, str(system), *extra, *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)


def refused(proc: subprocess.CompletedProcess[str], out: Path, *lines: str) -> str:
    """Assert exit 2, each of ``lines`` in the error, no traceback and that nothing ran; the error."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr
    assert err.startswith("cosim: configuration error: "), err
    assert "Traceback" not in err, err
    for line in lines:
        assert line in err, (line, err)
    assert not (out / "results.csv").exists() and not out.exists()
    assert "transport: memory" not in proc.stdout  # the header printed once the handshake is done
    return err


@pytest.fixture
def out(tmp_path: Path) -> Path:
    return tmp_path / "out"


def write(tmp_path: Path, text: str | bytes, name: str = "system.toml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def test_the_base_file_runs(tmp_path, out):
    proc = run(write(tmp_path, system_text()), out)
    assert proc.returncode == 0, proc.stderr
    assert (out / "results.csv").is_file()


# -- numbers that are not finite ----------------------------------------------------------------------
@pytest.mark.parametrize(("parameters", "line"), [
    ('fct = "tan", x0 = [nan, 1.0, 1.0]', "subsystem.A.parameters.x0[0]: nan is not a finite number"),
    ('x0 = [1.0, 1.0, +inf]', "subsystem.A.parameters.x0[2]: inf is not a finite number"),
    ('x0 = [1.0, 1.0, 1.0], scale = -inf', "subsystem.A.parameters.scale: -inf is not a finite number"),
    ('x0 = [1.0, 1.0, 1.0], table = { gains = [[1.0, 2.0], [3.0, -nan]] }',
     "subsystem.A.parameters.table.gains[1][1]: nan is not a finite number"),
])
def test_a_parameter_that_is_not_finite(tmp_path, out, parameters, line):
    path = write(tmp_path, system_text(parameters))
    err = refused(run(path, out), out, f"{path}: {line}")
    assert "problems" not in err  # the one problem


def test_many_non_finite_values_are_summed_up(tmp_path, out):
    path = write(tmp_path, system_text("x0 = [" + ", ".join(["nan"] * 1000) + "]"))
    err = refused(run(path, out), out, f"{path}: 4 problems:",
                  "subsystem.A.parameters.x0[0]: nan is not a finite number",
                  "subsystem.A.parameters.x0[2]: nan is not a finite number",
                  "subsystem.A.parameters.x0: 997 more values like these")
    assert "x0[3]" not in err


def test_a_toml_date_is_not_a_parameter(tmp_path, out):
    path = write(tmp_path, system_text('x0 = [1.0, 1.0, 1.0], start = 1979-05-27'))
    refused(run(path, out), out, f'{path}: subsystem.A.parameters.start: 1979-05-27 is a TOML date, which '
            'cannot be sent to a subsystem; write it as a string, "1979-05-27"')


def test_an_integer_outside_64_bits(tmp_path, out):
    path = write(tmp_path, system_text('x0 = [1.0, 1.0, 1.0], n = 99999999999999999999'))
    refused(run(path, out), out,
            f"{path}: subsystem.A.parameters.n: 99999999999999999999 is outside the 64-bit integer range")


# -- the file itself ----------------------------------------------------------------------------------
def test_a_directory(out):
    proc = run("examples/paper", out)
    refused(proc, out, "examples/paper: is a directory, not a system file (give a .toml file, e.g. "
            "examples/paper/")
    assert proc.stderr.rstrip().endswith(".toml)")


def test_a_directory_without_system_files(tmp_path, out):
    empty = tmp_path / "empty"
    empty.mkdir()
    refused(run(empty, out), out, f"{empty}: is a directory, not a system file (give a .toml file)")


@pytest.mark.parametrize("bom", [b"", b"\xef\xbb\xbf"])
def test_not_utf8(tmp_path, out, bom):
    data = bom + system_text(head="\n# caf\xe9: a comment in Latin-1").encode("latin-1")
    path = write(tmp_path, data)
    offset = data.index(b"\xe9")  # in the file as it is, byte-order mark included
    refused(run(path, out), out, f"{path}: not UTF-8 text (byte 0xe9 at offset {offset}, line 2); save it as "
            "UTF-8")


def test_utf16(tmp_path, out):
    path = write(tmp_path, system_text().encode("utf-16"))
    refused(run(path, out), out, f"{path}: not UTF-8 text: it starts with a UTF-16 byte-order mark")


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = write(tmp_path, b"\xef\xbb\xbf" + system_text().encode())
    assert load_system(path).config.subsystem("A").parameters["fct"] == "tan"


def test_a_file_larger_than_16_mib(tmp_path, out):
    path = write(tmp_path, system_text() + "# " + "x" * MAX_FILE_BYTES + "\n")
    size = path.stat().st_size
    refused(run(path, out), out, f"{path}: {size:,} bytes; a system file may have at most 16,777,216 bytes "
            "(16 MiB)")


def test_a_file_that_does_not_exist(tmp_path, out):
    refused(run(tmp_path / "nope.toml", out), out, f"system file {tmp_path / 'nope.toml'} does not exist")


# -- nesting ------------------------------------------------------------------------------------------
def test_an_array_nested_5000_deep(tmp_path, out):
    path = write(tmp_path, system_text("x = " + "[" * 5000 + "]" * 5000))
    err = refused(run(path, out), out,
                  f"{path}: subsystem.A.parameters.x: nested 5,000 levels deep; at most 32 are accepted")
    assert "problems" not in err


@pytest.mark.parametrize(("parameters", "line"), [
    ("x = " + "{ a = " * 5000 + "1" + " }" * 5000, "subsystem.A.parameters.x: nested 5,000 levels deep"),
    ("x" + ".a" * 5000 + " = 1", "subsystem.A.parameters.x: nested 5,000 levels deep"),  # dotted keys
    ("x = " + "[" * 100 + "]" * 100, "subsystem.A.parameters.x: nested 100 levels deep"),  # read, then refused
    ("x = " + "[" * 33 + "]" * 33, "subsystem.A.parameters.x: nested 33 levels deep"),
])
def test_other_deep_values(tmp_path, out, parameters, line):
    path = write(tmp_path, system_text(parameters))
    refused(run(path, out), out, f"{path}: {line}; at most 32 are accepted")


def test_a_deep_value_outside_the_parameters(tmp_path, out):
    path = write(tmp_path, system_text(boundary="initial = " + "[" * 5000 + "]" * 5000))
    err = refused(run(path, out), out, f"{path}: boundary.z.initial: nested 5,000 levels deep; at most 32 are "
                  "accepted")
    assert "problems" not in err  # not also "not a number", nor the constraint that refers to z


def test_brackets_in_strings_and_comments_are_not_nesting(tmp_path):
    """The deep value is found by its own brackets: those of strings, comments and table headers do not
    count, and the rest of the file is read as written."""
    strings = 's = "[[[{{{", t = \'[[[\', u = """\n]]]""", colour = "]]]"'
    head = "# [[[[ {{{{\ntitle = \'\'\'[[[\n{{{\'\'\'"
    deep = write(tmp_path, system_text(strings + ", x = " + "[" * 5000 + "]" * 5000, head=head), "deep.toml")
    with pytest.raises(ConfigError) as info:
        load_system(deep)
    assert info.value.problems == ["subsystem.A.parameters.x: nested 5,000 levels deep; at most 32 are accepted"]
    config = load_system(write(tmp_path, system_text(strings, head=head), "shallow.toml")).config
    assert config.title == "[[[\n{{{"
    assert config.subsystem("A").parameters == {"s": "[[[{{{", "t": "[[[", "u": "]]]", "colour": "]]]"}


def test_depth_32_is_accepted_and_33_is_not():
    def nest(n: int) -> object:
        value: object = 1.0
        for _ in range(n):
            value = [value]
        return value

    raw = base_raw()
    raw["subsystem"][0]["parameters"] = {"x": nest(MAX_DEPTH)}
    assert parse_system(copy.deepcopy(raw)).subsystem("A").parameters["x"] == nest(32)
    raw["subsystem"][0]["parameters"] = {"x": nest(MAX_DEPTH + 1)}
    with pytest.raises(ConfigError) as info:
        parse_system(raw)
    assert info.value.problems == ["subsystem.A.parameters.x: nested 33 levels deep; at most 32 are accepted"]


def base_raw() -> dict:
    return tomllib.loads(system_text())


# -- size ---------------------------------------------------------------------------------------------
def test_a_parameter_of_two_million_values(tmp_path, out):
    path = write(tmp_path, system_text("x0 = [" + ", ".join(["1.0"] * 2_000_000) + "]"))
    err = refused(run(path, out), out,
                  f"{path}: subsystem.A.parameters.x0: 2,000,000 values; at most 100,000 are accepted")
    assert "source" not in err


def test_the_values_of_a_subsystem_are_counted_together():
    raw = base_raw()
    raw["subsystem"][0]["parameters"] = {f"p{i}": [1.0] * 40_000 for i in range(3)}
    with pytest.raises(ConfigError) as info:
        parse_system(raw)
    assert info.value.problems == ["subsystem.A.parameters: 120,000 values in all; at most 100,000 are accepted"]
    raw = base_raw()
    raw["subsystem"][0]["parameters"] = {"x0": [1.0] * MAX_PARAMETER_VALUES}
    assert len(parse_system(raw).subsystem("A").parameters["x0"]) == MAX_PARAMETER_VALUES


def test_parameters_must_fit_in_one_message():
    raw = base_raw()
    raw["subsystem"][0]["parameters"] = {"text": "x" * MAX_FILE_BYTES}
    with pytest.raises(ConfigError) as info:
        parse_system(raw)
    [problem] = info.value.problems
    assert problem.startswith("subsystem.A.parameters: 16,777,2") and "fit in the describe request" in problem


# -- overrides go through the same checks -------------------------------------------------------------
@pytest.mark.parametrize(("override", "line"), [
    ("subsystem.A.parameters.x0=[nan,1,1]", "subsystem.A.parameters.x0[0]: nan is not a finite number"),
    ("subsystem.B.parameters.x0=[1,inf,1]", "subsystem.B.parameters.x0[1]: inf is not a finite number"),
    ("subsystem.A.parameters.x0=" + "[" * 5000 + "]" * 5000,
     "subsystem.A.parameters.x0: nested 5,000 levels deep; at most 32 are accepted"),
    ("subsystem.A.parameters.start=1979-05-27", "subsystem.A.parameters.start: 1979-05-27 is a TOML date"),
])
def test_overrides_are_checked_like_the_file(tmp_path, out, override, line):
    path = write(tmp_path, system_text())
    refused(run(path, out, "--set", override), out, f"{path}: {line}")


def test_every_problem_at_once(tmp_path, out):
    path = write(tmp_path, system_text('fct = "tan", x0 = [nan, 1.0, 1.0], deep = ' + "[" * 5000 + "]" * 5000,
                                       boundary="initial = 1.0\ncolour = 3"))
    refused(run(path, out, "--set", "subsystem.B.parameters.x0=[1,1,-inf]"), out,
            f"{path}: 4 problems:",
            "  - subsystem.A.parameters.x0[0]: nan is not a finite number\n"
            "  - subsystem.A.parameters.deep: nested 5,000 levels deep; at most 32 are accepted\n"
            "  - subsystem.B.parameters.x0[2]: -inf is not a finite number\n"
            "  - boundary.z.colour: unknown key; allowed here: name, initial, unit")


@pytest.mark.parametrize("command", ["describe", "coordinate", "acl"])
def test_every_command_that_reads_a_system_file(tmp_path, out, command):
    path = write(tmp_path, system_text('x0 = [nan, 1.0, 1.0]'))
    args = {"coordinate": ["--wait", "0"], "acl": ["--run", "r"]}.get(command, [])
    proc = run(path, out, *args, command=command)
    refused(proc, out, f"{path}: subsystem.A.parameters.x0[0]: nan is not a finite number")


def test_set_of_an_array_asks_for_the_whole_array_and_null_removes_a_key():
    from cosim_bus.runtime.local import memory_coordinator

    paper = ROOT / "examples" / "paper" / "fig6a.toml"
    with pytest.raises(ConfigError) as err:
        load_system(paper, ["subsystem.A.parameters.x0=1"])
    (problem,) = err.value.problems
    assert "x0 is an array of 3; give the whole array, e.g. --set subsystem.A.parameters.x0=[1, 1, 1]" in problem
    assert load_system(paper, ["subsystem.A.parameters.x0=[1.0, 1.0, 2.0]"]).config.subsystem("A").parameters[
        "x0"] == [1.0, 1.0, 2.0]
    # null takes an optional value out of the file: its default applies (eliminate = true needs no initial)
    vector = ROOT / "examples" / "electric" / "vector.toml"
    with pytest.raises(ConfigError, match="remove 'initial'"):
        memory_coordinator(load_system(vector, ["junction.node.eliminate=true"])).handshake()
    system = load_system(vector, ["junction.node.eliminate=true", "junction.node.bond.C3.initial=null"])
    bond = next(b for j in system.config.junctions for b in j.bonds if b.subsystem == "C3")
    assert bond.initial is None


# -- overrides choose an entry by its whole name ------------------------------------------------------
def two_names(first: str, second: str) -> str:
    """Fig. 6 (a) with its subsystems named ``first`` (A's class, x0 = [1, 1, 1]) and ``second`` (B's class,
    x0 = [-1, -1, -1]), in that order."""
    return f"""
[run]
dt = 0.1
t_end = 0.3

[[subsystem]]
name = "{first}"
source = "{PAPER_A}"
parameters = {{ fct = "tan", x0 = [1.0, 1.0, 1.0], integrator = "euler" }}
inputs = {{ u = "z" }}

[[subsystem]]
name = "{second}"
source = "{PAPER_B}"
parameters = {{ x0 = [-1.0, -1.0, -1.0], integrator = "euler" }}
inputs = {{ u = "z" }}

[[boundary]]
name = "z"
initial = 1.0

[[constraint]]
name = "g"
outputs = {{ "{first}.y" = 1.0, "{second}.y" = 1.0 }}
"""


@pytest.mark.parametrize(("first", "second"), [("AB", "A"), ("A", "AB")])
def test_an_override_changes_the_entry_of_its_name_and_not_one_whose_name_it_begins(first, second):
    raw = tomllib.loads(two_names(first, second))
    x0 = {first: [1.0, 1.0, 1.0], second: [-1.0, -1.0, -1.0]}
    for name, other in (("A", "AB"), ("AB", "A")):
        config = parse_system(copy.deepcopy(raw), [f"subsystem.{name}.parameters.x0=[5.0, 6.0, 7.0]"])
        assert config.subsystem(name).parameters["x0"] == [5.0, 6.0, 7.0], (name, first)
        assert config.subsystem(other).parameters["x0"] == x0[other], (name, first)
        assert [s.name for s in config.subsystems] == [first, second]
    with pytest.raises(ConfigError) as info:
        parse_system(copy.deepcopy(raw), ["subsystem.ABC.parameters.fct=atan"])
    assert info.value.problems == [f"--set subsystem.ABC.parameters.fct: no [[subsystem]] named 'ABC' "
                                   f"(have: {first}, {second})"]


@pytest.mark.parametrize(("first", "second"), [("AB", "A"), ("A", "AB")])
def test_load_system_applies_an_override_to_the_entry_of_its_name(tmp_path, first, second):
    system = load_system(write(tmp_path, two_names(first, second)),
                         ["subsystem.A.parameters.fct=atan", "subsystem.AB.parameters.integrator=rk4"])
    params = {s.name: s.parameters for s in system.config.subsystems}
    assert (params["A"].get("fct"), params["A"]["integrator"]) == ("atan", "euler")
    assert (params["AB"].get("fct"), params["AB"]["integrator"]) == ("tan" if first == "AB" else None, "rk4")


@pytest.mark.parametrize(("first", "second"), [("AB", "A"), ("A", "AB")])
def test_cosim_run_sets_the_subsystems_of_the_names_given(tmp_path, out, first, second):
    """The values set reach the subsystems of those names: A.y and AB.y start at their x0[0]."""
    proc = run(write(tmp_path, two_names(first, second)), out, "--set", "subsystem.A.parameters.x0=[-0.25, 0.0, 0.0]",
               "--set", "subsystem.AB.parameters.x0=[0.75, 0.0, 0.0]")
    assert proc.returncode == 0, proc.stderr
    header, rows = read_results(out / "results.csv")
    start = dict(zip(header, rows[0]))
    assert (start["A.y"], start["AB.y"]) == (-0.25, 0.75)
    resolved = {s["name"]: s["parameters"]["x0"] for s in json.loads((out / "summary.json").read_text())[
        "config"]["subsystem"]}
    assert resolved == {"A": [-0.25, 0.0, 0.0], "AB": [0.75, 0.0, 0.0]}

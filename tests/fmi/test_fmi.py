"""FMI 2.0 Model Exchange FMUs as subsystems (cosim_bus.fmi), with the example FMU of examples/fmu: the
paper's subsystem A compiled from C. Its results must equal those of the Python SubsystemA bit for bit
(both explicit Euler, both Jacobians by central differences), in memory and over Zenoh."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim_bus import Inputs
from cosim_bus.fmi import FMU, read_model_description
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.results import read_results

from ..conftest import load_script

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ROOT / "examples" / "fmu" / "paper_a"
XML = (SOURCES / "modelDescription.xml").read_text()
build = load_script(ROOT / "examples" / "fmu" / "build.py", "fmu_build")
SubsystemA = load_script(ROOT / "services" / "paper_a.py", "paper_a_reference").SubsystemA


@pytest.fixture(scope="module")
def fmu_path(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMU")
    return build.build(SOURCES, tmp_path_factory.mktemp("fmu"))


def results(path: Path) -> np.ndarray:
    return np.array(read_results(path / "results.csv")[1])


def cosim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, stdin=subprocess.DEVNULL)


def test_model_description_gives_the_states_and_the_chain_of_the_output():
    md = read_model_description(XML)
    assert (md.fmi_version, md.model_identifier, md.event_indicators) == ("2.0", "paper_a", 0)
    assert md.directional_derivatives
    assert [x.name for x in md.states] == ["x1", "x2", "x3"]
    y = next(v for v in md.variables if v.causality == "output")
    chain = md.chain(y)
    # y is the state x1 (same value reference), der(x1) the state x2, and der(x2) depends on u: q = 2
    assert [(lv.how, lv.variable.name) for lv in chain.levels] == [("state", "x1"), ("state", "x2"),
                                                                   ("variable", "der(x2)")]
    assert (chain.order, chain.inputs) == (2, ("u",))
    assert md.dependencies[chain.top.variable.index] == (1, 2, 5, 7)
    # without u among the dependencies of der(x2), y depends on no input: a source, or a recorded output
    free = read_model_description(XML.replace('dependencies="1 2 5 7"', 'dependencies="1 2 5"'))
    chain = free.chain(next(v for v in free.variables if v.causality == "output"), 2)
    assert chain.order is None and [lv.variable.name for lv in chain.levels] == ["x1", "x2", "der(x2)"]


def test_the_fmu_meets_the_subsystem_contract(fmu_path):
    sub = FMU(fmu=str(fmu_path), start={"x1": 0.5, "x2": -0.25, "x3": 2.0})
    desc = sub.describe()
    assert [i.name for i in desc.inputs] == ["u"]
    assert [(o.name, o.order) for o in desc.outputs] == [("y", 2)]
    assert sub.derivatives() == {"y": [0.5, -0.25]}
    assert sub.top({"u": 0.3}) == {"y": -0.5 + 0.25 - 2.0 + math.tan(0.3)}
    assert sub.derivatives() == {"y": [0.5, -0.25]}  # a z-query leaves the state alone
    ref = SubsystemA(fct="tan", x0=(0.5, -0.25, 2.0), integrator="euler")
    for k in range(20):
        u = Inputs({"u": 0.1 * math.sin(k)}, 0.1 * k)  # held over the step
        sub.step(0.1 * k, 0.1, u)
        ref.step(0.1 * k, 0.1, u)
        assert sub.derivatives() == ref.derivatives()  # the same Euler steps, bit for bit
        assert sub.top({"u": 0.2}) == ref.top({"u": 0.2})
    saved = sub.save_state()
    before = sub.derivatives()
    sub.step(2.0, 0.1, {"u": 1.0})
    assert sub.derivatives() != before
    sub.restore_state(saved)
    assert sub.derivatives() == before


def test_directional_derivatives_give_the_jacobian_of_an_fmu_named_as_source(fmu_path):
    bound = load_class(str(fmu_path))  # as `source = "paper_a.fmu"` names it
    assert bound.offers_jacobian() and not FMU.offers_jacobian()
    sub, ref = bound(start={"x1": 0.5, "x2": -0.25, "x3": 2.0}), SubsystemA(x0=(0.5, -0.25, 2.0))
    for u in (-1.2, 0.0, 0.3, 1.5):
        assert sub.top_jacobian({"u": u}) == ref.top_jacobian({"u": u})


def test_two_instances_do_not_share_state(fmu_path):
    a, b = FMU(fmu=str(fmu_path)), FMU(fmu=str(fmu_path))
    # each loads its own copy of the library, so that an FMU's globals are not shared either
    assert a._inst.fmu.dll._handle != b._inst.fmu.dll._handle
    a.step(0.0, 0.1, {"u": 1.0})
    assert b.derivatives() == {"y": [1.0, 1.0]}
    assert a.derivatives() != b.derivatives()


@pytest.mark.parametrize("zquery, form, jacobian", [("window", "file", "auto"), ("exact", "file", "auto"),
                                                    ("exact", "class", "fd"), ("window", "class", "fd")])
def test_a_run_with_the_fmu_equals_the_python_subsystem(fmu_path, tmp_path, zquery, form, jacobian):
    """The FMU named as the source (``source = "part.fmu"``: its directional derivatives give d y''/du, as
    the Python A's analytic one does) or as the class's parameter (central differences on both sides)."""
    common = ["--no-plots", "--transport", "memory", "--set", f"coordinator.zquery={zquery}",
              "--set", f"coordinator.jacobian={jacobian}"]
    py = cosim("run", "examples/paper/fig6a.toml", "--out", str(tmp_path / "py"), *common)
    named = (["--set", f"subsystem.A.source={json.dumps(str(fmu_path))}"] if form == "file" else
             ["--set", "subsystem.A.source=cosim_bus.fmi:FMU",
              "--set", f"subsystem.A.parameters.fmu={json.dumps(str(fmu_path))}"])
    fmu = cosim("run", "examples/fmu/fig6a_fmu.toml", "--out", str(tmp_path / "fmu"), *common, *named)
    assert py.returncode == 0 and fmu.returncode == 0, fmu.stdout + fmu.stderr
    assert "outputs y (q=2)" in fmu.stdout
    np.testing.assert_array_equal(results(tmp_path / "fmu"), results(tmp_path / "py"))


def test_over_zenoh_the_fmu_runs_in_its_own_service_process(fmu_path, tmp_path):
    """`cosim run`: the FMU is loaded by a `cosim serve cosim_bus.fmi:FMU` child, found relative to the
    system file's folder; the results equal the memory run's."""
    (tmp_path / "sys").mkdir()
    (tmp_path / "sys" / "paper_a.fmu").write_bytes(fmu_path.read_bytes())
    text = (ROOT / "examples" / "fmu" / "fig6a_fmu.toml").read_text().replace(
        "../../services/", f"{ROOT / 'services'}/")
    (tmp_path / "sys" / "fig6a.toml").write_text(text)
    mem = cosim("run", str(tmp_path / "sys" / "fig6a.toml"), "--out", str(tmp_path / "mem"), "--no-plots",
                "--transport", "memory")
    bus = cosim("run", str(tmp_path / "sys" / "fig6a.toml"), "--out", str(tmp_path / "bus"), "--no-plots")
    assert mem.returncode == 0 and bus.returncode == 0, bus.stdout + bus.stderr
    assert "started A (pid" in bus.stdout
    np.testing.assert_allclose(results(tmp_path / "bus"), results(tmp_path / "mem"), rtol=0, atol=1e-12,
                               equal_nan=True)


def _fmu_with(tmp_path: Path, xml: str, binary: bytes | None = b"not a library", name: str = "bad.fmu") -> str:
    path = tmp_path / name
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
        if binary is not None:
            z.writestr("binaries/linux64/paper_a.so", binary)
    return str(path)


@pytest.mark.parametrize("change, message", [
    (('fmiVersion="2.0"', 'fmiVersion="4.0"'), "the FMU is FMI 4.0, which cosim_bus.fmi cannot load"),
    (('<ModelExchange modelIdentifier="paper_a"', '<CoSimulation modelIdentifier="paper_a"'),
     "is a Co-Simulation FMU (no <ModelExchange> element)"),
    (('numberOfEventIndicators="0"', 'numberOfEventIndicators="2"'),
     'has 2 event indicators: set parameters.events = "located" (each event found inside the step'),
    (('<fmiModelDescription', '<fmiModelDescription x="'), "modelDescription.xml is not valid XML"),
    (('causality="input"', 'causality="inputs"'), "modelDescription.xml does not validate against the FMI schema"),
])
def test_an_fmu_that_cannot_work_is_refused_with_the_reason(tmp_path, change, message):
    if "linux" not in sys.platform:
        pytest.skip("the archives here carry a linux64 binary")
    with pytest.raises(ValueError) as exc:
        FMU(fmu=_fmu_with(tmp_path, XML.replace(*change)))
    assert message in str(exc.value)


def test_bad_files_and_parameters_are_refused_with_the_reason(tmp_path, fmu_path):
    cases = [
        ({}, "fmu: give the path of a Model Exchange FMU"),
        ({"fmu": str(tmp_path / "none.fmu")}, "none.fmu does not exist (relative paths start at"),
        ({"fmu": str(fmu_path), "start": {"nope": 1.0}}, "start: the FMU has no variable 'nope'"),
        ({"fmu": str(fmu_path), "start": {"x1": "1"}}, "start: 'x1' is a Real variable; give a number, not '1'"),
        ({"fmu": str(fmu_path), "integrator": "gear"}, "unknown integrator 'gear'"),
    ]
    (tmp_path / "text.fmu").write_text("hello")
    cases.append(({"fmu": str(tmp_path / "text.fmu")}, "text.fmu: it is not an FMU (not a zip archive)"))
    with zipfile.ZipFile(tmp_path / "empty.fmu", "w") as z:
        z.writestr("README", "nothing")
    cases.append(({"fmu": str(tmp_path / "empty.fmu")}, "empty.fmu: it holds no modelDescription.xml"))
    cases.append(({"fmu": _fmu_with(tmp_path, XML, binary=None, name="nobin.fmu")},
                  "nobin.fmu: it has no binary for this platform (binaries/linux64/paper_a.so); it has: "
                  "no binaries"))
    cases.append(({"fmu": _fmu_with(tmp_path, XML, name="junk.fmu")}, "cannot load the FMU's library of junk.fmu"))
    for params, message in cases:
        with pytest.raises(ValueError) as exc:
            FMU(**params)
        assert message in str(exc.value), (params, str(exc.value))


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
def test_a_wrong_fmu_stops_the_run_before_step_0(tmp_path, transport):
    """Named as the source, an FMU that cannot work is refused with the system file, before any process
    starts; named as a parameter, by the service's answer to the describe request."""
    (tmp_path / "text.fmu").write_text("hello")
    proc = cosim("run", "examples/fmu/fig6a_fmu.toml", "--out", str(tmp_path / "out"), "--transport", transport,
                 "--set", f"subsystem.A.source={json.dumps(str(tmp_path / 'text.fmu'))}")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "subsystem.A.source: text.fmu: it is not an FMU (not a zip archive)" in proc.stderr
    assert "started A" not in proc.stdout
    proc = cosim("run", "examples/fmu/fig6a_fmu.toml", "--out", str(tmp_path / "out"), "--transport", transport,
                 "--set", "subsystem.A.source=cosim_bus.fmi:FMU",
                 "--set", f"subsystem.A.parameters.fmu={json.dumps(str(tmp_path / 'text.fmu'))}")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"subsystem.A.parameters: FMU: fmu: {tmp_path / 'text.fmu'}: it is not an FMU (not a zip archive)" in \
        proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


def test_a_missing_fmu_file_is_a_configuration_error(tmp_path):
    proc = cosim("run", "examples/fmu/fig6a_fmu.toml", "--out", str(tmp_path / "out"), "--transport", "memory",
                 "--set", "subsystem.A.source=nope.fmu")
    assert proc.returncode == 2
    assert f"subsystem.A.source: file {ROOT / 'examples' / 'fmu' / 'nope.fmu'} does not exist" in proc.stderr


def end_stop_reference(steps: int, dt: float, u: float, k: float = 10.0) -> list[float]:
    """The end stop of examples/fmu/end_stop with its events at the step boundaries, in Python."""
    x, contact, out = 0.0, 0, []
    for _ in range(steps):
        before = x - 1.0
        x = x + dt * (u - contact * k * (x - 1.0))
        if (before > 0) != (x - 1.0 > 0):
            contact = int(x > 1.0)
        out.append(x)
    return out


@pytest.fixture(scope="module")
def end_stop(tmp_path_factory) -> Path:
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMU")
    return build.build(ROOT / "examples" / "fmu" / "end_stop", tmp_path_factory.mktemp("fmu"))


def test_an_fmu_with_events_needs_them_asked_for(end_stop):
    with pytest.raises(ValueError) as exc:
        FMU(fmu=str(end_stop))
    assert 'has 1 event indicator: set parameters.events = "located"' in str(exc.value)
    with pytest.raises(ValueError, match='events must be "refuse", "at-steps" or "located", got \'always\''):
        FMU(fmu=str(end_stop), events="always")


def test_events_are_handled_at_the_step_boundaries(end_stop):
    sub = FMU(fmu=str(end_stop), events="at-steps")
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("y", 1)]
    got = []
    for k in range(60):
        sub.step(0.05 * k, 0.05, {"u": 1.0})
        got.append(sub.derivatives()["y"][0])
    assert got == end_stop_reference(60, 0.05, 1.0)  # bit for bit, the contact switched where it crossed
    assert sub.events_handled >= 1 and got[-1] == pytest.approx(1.1, abs=1e-3)  # resting on the stop
    assert sub.top({"u": 2.0}) == {"y": 2.0 - 10.0 * (got[-1] - 1.0)}  # in contact: the stop pushes back
    saved = sub.save_state()
    for events in ("at-steps", "located"):
        fresh = FMU(fmu=str(end_stop), events=events)  # as after a restart of the service
        fresh.restore_state(saved)
        assert fresh.top({"u": 2.0}) == sub.top({"u": 2.0})  # the contact follows from the restored state


def test_cosim_fmu_tells_what_an_fmu_offers_and_gives_its_table(fmu_path, tmp_path):
    proc = cosim("fmu", str(fmu_path), "--name", "A")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == ("paper_a.fmu: PaperA, FMI 2.0 Model Exchange (paper_a); binaries: linux64; made by "
                        "cosim-bus examples/fmu")
    # its only variables of causality parameter would be listed here; what start = { ... } can set is its states
    assert lines[2:4] == ['  parameters: none (no variable of causality "parameter" in modelDescription.xml)',
                          "  start values of the states (set with start = { ... }): x1 = 1, x2 = 1, x3 = 1"]
    assert "    y  relative order 2: y = x1, y' = x2, y'' = der(x2) (depends on u)" in lines
    assert "  3 continuous states, no event indicators; directional derivatives: yes" in lines
    readme = (ROOT / "examples" / "fmu" / "README.md").read_text()
    assert f"```\n{proc.stdout}```" in readme  # the README shows this report as it is
    table = "\n".join(line[2:] for line in lines[lines.index("as a subsystem of a system file:") + 1:])
    assert table.startswith('[[subsystem]]\nname = "A"\nsource = "paper_a.fmu"\n') and "orders = { y = 2 }" in table
    # the table, its inputs filled in, replaces the Python A of the paper's system and runs
    paper = (ROOT / "examples" / "paper" / "fig6a.toml").read_text()
    b = paper.index("[[subsystem]]\nname = \"B\"")
    a = paper.index("[[subsystem]]\nname = \"A\"")
    system = paper[:a] + table.replace('u = "..."', 'u = "z"') + "\n\n" + paper[b:]
    (tmp_path / "fig6a.toml").write_text(system.replace("../../services/", f"{ROOT / 'services'}/"))
    (tmp_path / "paper_a.fmu").write_bytes(fmu_path.read_bytes())
    run = cosim("run", str(tmp_path / "fig6a.toml"), "--transport", "memory", "--out", str(tmp_path / "out"),
                "--no-plots", "-q")
    assert run.returncode == 0, run.stdout + run.stderr


def test_cosim_fmu_says_why_an_fmu_would_be_refused(tmp_path):
    free = _fmu_with(tmp_path, XML.replace('dependencies="1 2 5 7"', 'dependencies="1 2 5"'))
    proc = cosim("fmu", free)  # y depends on no input: a source, accepted (a constraint on it is another matter)
    assert proc.returncode == 0, proc.stderr
    assert ("    y  depends on no input (a source, or recorded or fed to an ordinary link): order 0 unless "
            "orders = { y = q }; y = x1, y' = x2, y'' = der(x2)") in proc.stdout
    assert "orders = { y = 0 }" in proc.stdout
    (tmp_path / "text.fmu").write_text("hello")
    proc = cosim("fmu", str(tmp_path / "text.fmu"))
    assert proc.returncode == 1 and "cosim-bus would refuse text.fmu: it is not an FMU (not a zip archive)" in \
        proc.stderr


def test_start_values_of_every_type(end_stop):
    """A Boolean parameter switches the stop off; a Real one changes its stiffness; wrong types are named."""
    free = FMU(fmu=str(end_stop), events="at-steps", start={"enabled": False})
    for k in range(60):
        free.step(0.05 * k, 0.05, {"u": 1.0})
    assert free.derivatives()["y"][0] == pytest.approx(3.0)  # through the stop: x = u t
    stiff = FMU(fmu=str(end_stop), events="at-steps", start={"k": 20.0})
    for k in range(60):
        stiff.step(0.05 * k, 0.05, {"u": 1.0})
    assert stiff.derivatives()["y"][0] == pytest.approx(1.05, abs=1e-3)  # rests at 1 + u/k
    report = cosim("fmu", str(end_stop)).stdout
    assert "  parameters (set with start = { ... }): k = 10 (Real), enabled = true (Boolean)" in report
    assert "  start values of the states (set with start = { ... }): x = 0" in report
    for start, message in [({"enabled": 1}, "'enabled' is a Boolean variable; give true or false, not 1"),
                           ({"k": True}, "'k' is a Real variable; give a number, not True")]:
        with pytest.raises(ValueError) as exc:
            FMU(fmu=str(end_stop), events="at-steps", start=start)
        assert message in str(exc.value)


def test_located_events_take_effect_where_they_happen(end_stop):
    """u = 0.7 reaches the stop at t = 1/0.7 = 1.43 s, inside a step of 0.1 s. Located, the contact starts
    there; at the step boundary, at 1.5 s. Against the exact solution (examples/fmu/events.py)."""
    found = load_script(ROOT / "examples" / "fmu" / "events.py", "fmu_events").largest_errors(end_stop)
    errors = {events: worst for events, (worst, _) in found.items()}
    for _, handled in found.values():
        assert handled == 1
    assert errors["located"] < 1e-6 < 1e-3 < errors["at-steps"], errors

"""FMUs with the features of tool exports, alone and coupled (examples/fmu, built here): an output of order 2
whose derivatives are variables of their own (oscillator), an input-free source (sine_source), discrete,
Integer and Boolean ports (ports). Alone they are checked against their exact solutions and FMPy's own
simulation; coupled, through the real CLI, in memory and over Zenoh."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from cosim_bus import Inputs  # noqa: E402
from cosim_bus.fmi import FMU  # noqa: E402
from cosim_bus.runtime.results import read_results  # noqa: E402

from ..bus.conftest import cosim  # noqa: E402
from ..conftest import load_script  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
build = load_script(ROOT / "examples" / "fmu" / "build.py", "fmu_tool_exports_build")


@pytest.fixture
def fmus(tool_fmus) -> dict[str, Path]:
    return tool_fmus


def test_order_two_through_a_derivative_of_its_own(fmus):
    """x'' = (F - k x - c v) / m, had as the derivative of der(x) along the flow: exactly with the FMU's
    directional derivatives, to about 1e-9 by central differences along the flow."""
    sub = FMU(fmu=str(fmus["oscillator"]), integrator="rk4", substeps=4, start={"x": 0.3, "v": -0.2})
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("x", 2)]
    for k in range(7):
        sub.step(0.1 * k, 0.1, Inputs({"F": 0.5}))
    x, v = sub.derivatives()["x"]
    for f in (-1.0, 2.0):
        assert sub.top({"F": f})["x"] == pytest.approx((f - 4.0 * x - 0.4 * v) / 1.0, rel=1e-14, abs=1e-14)
    assert sub.derivatives()["x"] == [x, v]  # the states are restored after the evaluations along the flow
    sub._dd = False  # as an FMU without directional derivatives
    assert sub.top({"F": 2.0})["x"] == pytest.approx((2.0 - 4.0 * x - 0.4 * v), abs=1e-8)
    # alone, against FMPy's simulation of the same FMU (CVode, tight tolerance), F = 0
    free = FMU(fmu=str(fmus["oscillator"]), integrator="rk4", substeps=20)
    got = []
    for k in range(30):
        free.step(0.1 * k, 0.1, Inputs({"F": 0.0}))
        got.append(free.derivatives()["x"][0])
    ref = fmpy.simulate_fmu(str(fmus["oscillator"]), stop_time=3.0, output_interval=0.1, relative_tolerance=1e-10,
                            output=["x"])
    np.testing.assert_allclose(got, ref["x"][1:31], atol=1e-8)


def test_an_input_free_fmu_is_a_source_with_the_derivatives_asked_for(fmus):
    plain = FMU(fmu=str(fmus["sine_source"]), integrator="rk4", substeps=10)
    assert [(o.name, o.order) for o in plain.describe().outputs] == [("y", 0)] and plain.describe().inputs == ()
    sub = FMU(fmu=str(fmus["sine_source"]), integrator="rk4", substeps=10, orders={"y": 2})
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("y", 2)]
    for k in range(5):
        sub.step(0.1 * k, 0.1, Inputs({}))
    t = 0.5  # y = A sin(w t) with A = 1.5, w = 2
    y, dy = sub.derivatives()["y"]
    assert (y, dy) == (pytest.approx(1.5 * math.sin(2 * t), abs=1e-8), pytest.approx(3.0 * math.cos(2 * t), abs=1e-8))
    assert sub.top({})["y"] == pytest.approx(-6.0 * math.sin(2 * t), abs=1e-7)
    with pytest.raises(ValueError, match="orders: the FMU has no output 'z'"):
        FMU(fmu=str(fmus["sine_source"]), orders={"z": 1})
    with pytest.raises(ValueError, match="orders: output 'x' depends on F with relative order 2"):
        FMU(fmu=str(fmus["oscillator"]), orders={"x": 1})


def test_discrete_integer_and_boolean_ports_take_part(fmus):
    """gain (discrete), gear (Integer) and enable (Boolean) are set in event mode at the step's start when they
    change (the FMU refuses them at any other time); count and positive are outputs of order 0."""
    sub = FMU(fmu=str(fmus["ports"]), integrator="rk4", events="located")
    assert [(i.name) for i in sub.describe().inputs] == ["u", "gain", "gear", "enable"]
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("y", 1), ("count", 0), ("positive", 0)]
    x = sub.derivatives()["y"][0]
    u = {"u": 1.0, "gain": 2.0, "gear": 2.0, "enable": 1.0}
    sub.step(0.0, 0.1, Inputs(u))
    x1 = sub.derivatives()["y"][0]
    # x' = gain gear u - x, from x: the RK4 step of a linear equation
    h, a = 0.1, 4.0
    assert x1 == pytest.approx(a + (x - a) * (1 - h + h**2 / 2 - h**3 / 6 + h**4 / 24), abs=1e-12)
    top = sub.top({**u, "gain": 0.0, "gear": 0.0})  # held over the step: a trial value of a discrete input is not
    assert top["y"] == pytest.approx(4.0 - x1, abs=1e-12)  # the FMU's until the next step sets it
    sub.step(0.1, 0.1, Inputs({**u, "enable": 0.0}))
    assert sub.top(u)["y"] == pytest.approx(-sub.derivatives()["y"][0], abs=1e-12)  # enable off: x' = -x
    assert sub.top(u)["positive"] == float(sub.derivatives()["y"][0] > 0)


SYSTEM = (ROOT / "examples" / "fmu" / "track.toml").read_text()


@pytest.mark.parametrize("transport, coupling, order, bound", [("memory", "hold", 1, 1e-2),
                                                                ("zenoh", "iterate", 1, 2e-4),
                                                                ("memory", "iterate", 3, 2e-6)])
def test_coupled_the_oscillator_follows_the_source_and_the_ports_are_recorded(fmus, tmp_path, transport, coupling,
                                                                              order, bound):
    """Held, x lags the source by the within-step drift (3.8e-3 here); iterated with inputs as polynomials over
    the step (the FMUs repeat steps from checkpoints kept in memory), it follows to 7e-5, and to 9.8e-7 with the
    cubic (order 3), whose start-up repeats the FMUs' first step over parts of it (the sources' too)."""
    for path in fmus.values():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    (tmp_path / "track.toml").write_text(SYSTEM)
    proc = cosim("run", str(tmp_path / "track.toml"), "--out", str(tmp_path / "out"), "--no-plots",
                 "--transport", transport, "--set", f"coordinator.coupling={coupling}",
                 "--set", f"coordinator.coupling_order={order}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "subsystem mass: oscillator.fmu; outputs x (q=2)" in proc.stdout
    names, rows = read_results(tmp_path / "out" / "results.csv")
    data = np.array(rows)
    col = {n: data[:, i] for i, n in enumerate(names)}
    late = col["t"] > 3.0
    assert np.max(np.abs(col["g.track"][late])) < bound  # x follows y = 1.5 sin(2 t)
    np.testing.assert_allclose(col["reference.y"], 1.5 * np.sin(2 * col["t"]), atol=1e-7)
    # the force that does it: m x'' + c x' + k x with x = y
    t = col["t"][late]
    expected = -6.0 * np.sin(2 * t) + 0.4 * 3.0 * np.cos(2 * t) + 4.0 * 1.5 * np.sin(2 * t)
    assert np.max(np.abs(col["z.force"][late] - expected)) < (0.1 if coupling == "hold" else 0.05)
    assert set(np.unique(col["logic.positive"])) == {0.0, 1.0}
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["converged"]
    assert (summary["coupling_startup_passes"] > 0) == (order >= 2)


def test_a_call_the_fmu_refuses_is_reported_with_the_fmus_own_log_line(fmus, tmp_path):
    for path in fmus.values():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    (tmp_path / "track.toml").write_text(SYSTEM)
    proc = cosim("run", str(tmp_path / "track.toml"), "--out", str(tmp_path / "out"), "--no-plots",
                 "--transport", "memory", "--set", 'subsystem.mass.parameters.start={ "der(x)" = 2.0 }')
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert ("oscillator.fmu: the start value 2.0 of 'der(x)' was refused: fmi2SetReal returned fmi2Error; the FMU "
            "logged: fmi2SetReal: value reference 1 is no Real variable that can be set") in proc.stderr


def test_port_names_as_tools_write_them_cross_the_bus_and_reach_the_results(tmp_path):
    """``flange.f`` and ``flange.s[1]``: in the system file (quoted keys), on the Zenoh wire, in results.csv."""
    (tmp_path / "parts.py").write_text('''
from cosim_bus import Description, Input, Output, Subsystem


class Mass(Subsystem):
    def __init__(self, x0: float = 1.0) -> None:
        self.x, self.v = x0, 0.0

    def describe(self):
        return Description(inputs=[Input("flange.f")], outputs=[Output("flange.s[1]", 2)])

    def step(self, t, dt, u):
        self.x, self.v = self.x + dt * self.v, self.v + dt * u["flange.f"]

    def derivatives(self):
        return {"flange.s[1]": [self.x, self.v]}

    def top(self, u):
        return {"flange.s[1]": u["flange.f"]}
''')
    (tmp_path / "dots.toml").write_text('''
[run]
dt = 0.1
t_end = 1.0
[[subsystem]]
name = "A"
source = "parts.py:Mass"
inputs = { "flange.f" = "z" }
orders = { "flange.s[1]" = 2 }
[[boundary]]
name = "z"
[[constraint]]
name = "g"
outputs = { "A.flange.s[1]" = 1.0 }
''')
    proc = cosim("run", str(tmp_path / "dots.toml"), "--out", str(tmp_path / "out"), "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "subsystem A: parts.py:Mass; outputs flange.s[1] (q=2)" in proc.stdout
    names, rows = read_results(tmp_path / "out" / "results.csv")
    assert "A.flange.s[1]" in names and len(rows) == 11
    assert rows[1][names.index("A.flange.s[1]")] == 1.0  # x0 + dt v with v = 0


def stiff_exact(t: float, force: float = 100.0, k: float = 1e4, c: float = 1e3) -> float:
    """x of x'' + c x' + k x = F from x = 1, v = 0 (m = 1): eigenvalues near -10 and -990."""
    lam = np.roots([1.0, c, k])
    rest = force / k
    a = np.linalg.solve(np.array([[1.0, 1.0], lam]), [1.0 - rest, 0.0])
    return float(rest + a[0] * np.exp(lam[0] * t) + a[1] * np.exp(lam[1] * t))


def test_cvode_integrates_a_stiff_export_where_fixed_steps_blow_up(fmus):
    stiff = {"k": 1e4, "c": 1e3}
    cv = FMU(fmu=str(fmus["oscillator"]), integrator="cvode", rtol=1e-10, start=stiff)
    rk = FMU(fmu=str(fmus["oscillator"]), integrator="rk4", start=stiff)
    for k in range(20):
        cv.step(0.1 * k, 0.1, Inputs({"F": 100.0}))
        rk.step(0.1 * k, 0.1, Inputs({"F": 100.0}))
        assert cv.derivatives()["x"][0] == pytest.approx(stiff_exact(0.1 * (k + 1)), abs=1e-8)
    assert not abs(rk.derivatives()["x"][0]) < 1.0  # RK4 with dt = 0.1 against an eigenvalue of -990
    saved = cv.save_state()  # a repeat from a checkpoint restarts CVode from the restored states
    cv.step(2.0, 0.1, Inputs({"F": 100.0}))
    after = cv.derivatives()
    cv.restore_state(saved)
    cv.step(2.0, 0.1, Inputs({"F": 100.0}))
    assert cv.derivatives() == after
    with pytest.raises(ValueError, match=r"rtol must be a number from 1e-14 to 0\.1"):
        FMU(fmu=str(fmus["oscillator"]), integrator="cvode", rtol=0.5)
    # atol replaces rtol times the nominal values as the absolute tolerance: a loose one shows
    errors = {}
    for atol in (None, 1e-12, 1e-3):
        sub = FMU(fmu=str(fmus["oscillator"]), integrator="cvode", rtol=1e-5, atol=atol, start=stiff)
        worst = 0.0
        for k in range(20):
            sub.step(0.1 * k, 0.1, Inputs({"F": 100.0}))
            worst = max(worst, abs(sub.derivatives()["x"][0] - stiff_exact(0.1 * (k + 1))))
        errors[atol] = worst
    assert errors[1e-12] < errors[None] < 1e-4 < errors[1e-3], errors


@pytest.mark.parametrize("name", ["oscillator_cs", "oscillator3_cs"])
def test_a_co_simulation_fmu_gives_order_two_by_probing_its_saved_state(fmus, name):
    """The Co-Simulation oscillators (FMI 2.0 and 3.0) step themselves; x'' at trial forces comes from short
    probing steps from the FMU's saved state, the state restored after them."""
    from cosim_bus.fmi import CoSimulationFMU, fmu_class
    from cosim_bus.fmi.archive import check_fmu

    md, names, _ = check_fmu(fmus[name])
    bound = fmu_class(fmus[name], md, names)  # as source = "oscillator_cs.fmu" names it
    assert issubclass(bound, CoSimulationFMU) and bound.offers_checkpoints()
    sub = bound()
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("x", 2), ("v", 1), ("spring_force", 1)]
    me = FMU(fmu=str(fmus["oscillator"]), integrator="rk4", substeps=100)
    for k in range(5):
        sub.step(0.1 * k, 0.1, Inputs({"F": 0.5}))
        me.step(0.1 * k, 0.1, Inputs({"F": 0.5}))
    x, v = sub.derivatives()["x"]
    assert (x, v) == (pytest.approx(me.derivatives()["x"][0], abs=1e-9), pytest.approx(me.derivatives()["x"][1],
                                                                                          abs=1e-6))
    for force in (-1.0, 2.0):
        assert sub.top({"F": force})["x"] == pytest.approx(force - 4.0 * x - 0.4 * v, abs=1e-7)
    # smooth in the input: a difference over 1e-6 gives d x''/dF = 1/m, as window series and differences need
    slope = (sub.top({"F": 2.0 + 1e-6})["x"] - sub.top({"F": 2.0})["x"]) / 1e-6
    assert slope == pytest.approx(1.0, abs=1e-4)
    assert sub.derivatives()["x"][0] == x  # probing left the state as it was
    saved = sub.save_state()
    sub.step(0.5, 0.1, Inputs({"F": 3.0}))
    after = sub.derivatives()
    sub.restore_state(saved)
    sub.step(0.5, 0.1, Inputs({"F": 3.0}))
    assert sub.derivatives() == after
    with pytest.raises(ValueError, match="is a Co-Simulation FMU"):
        FMU(fmu=str(fmus[name]))


def test_a_co_simulation_fmu_in_a_coupled_run(fmus, tmp_path):
    """The tracking system of above with the mass as the FMI 2.0 Co-Simulation oscillator, over Zenoh."""
    for path in fmus.values():
        (tmp_path / path.name).write_bytes(path.read_bytes())
    system = SYSTEM.replace('source = "oscillator.fmu"\nparameters = { integrator = "rk4", substeps = 4, start = { '
                            'x = 0.0, v = 3.0 } }', 'source = "oscillator_cs.fmu"\nparameters = { start = { x = 0.0, '
                            'v = 3.0 } }')
    assert "oscillator_cs.fmu" in system
    (tmp_path / "track.toml").write_text(system)
    proc = cosim("run", str(tmp_path / "track.toml"), "--out", str(tmp_path / "out"), "--no-plots")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "subsystem mass: oscillator_cs.fmu; outputs x (q=2), v (q=1), spring_force (q=1)" in proc.stdout
    names, rows = read_results(tmp_path / "out" / "results.csv")
    data = np.array(rows)
    late = data[:, names.index("t")] > 3.0
    assert np.max(np.abs(data[late, names.index("g.track")])) < 1e-2


def test_a_call_refused_mid_run_keeps_the_steps_and_names_the_fmus_log_line(fmus, tmp_path):
    """The oscillator made to refuse its force after t = 0.5 s (its own C source, changed here): the run fails
    at that step with the FMU's log line in the message and summary.json, and keeps the steps before it."""
    source = tmp_path / "src" / "oscillator"
    source.mkdir(parents=True)
    (source / "modelDescription.xml").write_bytes((ROOT / "examples/fmu/oscillator/modelDescription.xml").read_bytes())
    c = (ROOT / "examples/fmu/oscillator/oscillator.c").read_text()
    hook = "    if (vr == F || before_initialization_ends(m)) return NULL;"
    assert hook in c
    (source / "oscillator.c").write_text(c.replace(hook, '    if (vr == F && m->time > 0.5) return "F: the '
                                                         'actuator is locked after t = 0.5 s";\n' + hook))
    build.build(source, tmp_path)  # tmp_path/oscillator.fmu
    for name in ("sine_source", "ports"):
        (tmp_path / fmus[name].name).write_bytes(fmus[name].read_bytes())
    (tmp_path / "track.toml").write_text(SYSTEM)
    proc = cosim("run", str(tmp_path / "track.toml"), "--out", str(tmp_path / "out"), "--no-plots")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "oscillator.fmu: fmi2SetReal returned fmi2Error; the FMU logged: " in summary["message"]
    assert "F: the actuator is locked after t = 0.5 s" in summary["message"]
    names, rows = read_results(tmp_path / "out" / "results.csv")
    assert 9 <= len(rows) <= 12 and rows[-1][names.index("t")] <= 0.55  # the steps before it are kept


def test_a_co_simulation_fmu_with_output_derivatives_gives_them_instead_of_probing(tmp_path):
    """oscillator_cs changed here to give x', x'' and v' (maxOutputDerivativeOrder 2): y^(q) comes from
    fmi2GetRealOutputDerivatives at the trial inputs, exactly."""
    from cosim_bus.fmi import CoSimulationFMU

    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMUs")
    source = tmp_path / "src" / "oscillator_cs"
    source.mkdir(parents=True)
    xml = (ROOT / "examples/fmu/oscillator_cs/modelDescription.xml").read_text()
    assert 'maxOutputDerivativeOrder="0"' in xml
    (source / "modelDescription.xml").write_text(xml.replace('maxOutputDerivativeOrder="0"',
                                                             'maxOutputDerivativeOrder="2"'))
    c = (ROOT / "examples/fmu/oscillator_cs/oscillator_cs.c").read_text()
    c = c.replace('#include "fmi2_model.h"', '#define OUTPUT_DERIVATIVES 1\n#include "fmi2_model.h"')
    c += '''
static int output_derivative(Model *m, fmi2ValueReference vr, int order, double *value) {
    if (vr == X && order == 1) *value = m->v[V];
    else if ((vr == X && order == 2) || (vr == V && order == 1)) *value = m->v[DER_V];
    else if (vr == SPRING_FORCE && order == 1) *value = m->v[K] * m->v[V] + m->v[C] * m->v[DER_V];
    else return 0;
    return 1;
}
'''
    (source / "oscillator_cs.c").write_text(c)
    sub = CoSimulationFMU(fmu=str(build.build(source, tmp_path)), probe=0.1)
    assert [(o.name, o.order) for o in sub.describe().outputs] == [("x", 2), ("v", 1), ("spring_force", 1)]
    assert {how for _, how in sub._orders.values()} == {"output derivatives"}
    for k in range(5):
        sub.step(0.1 * k, 0.1, Inputs({"F": 0.5}))
    x, v = sub.derivatives()["x"]
    assert sub.derivatives()["v"] == [v]
    for force in (-1.0, 2.0):
        top = sub.top({"F": force})
        assert top["x"] == pytest.approx(force - 4.0 * x - 0.4 * v, rel=1e-15, abs=1e-15)
        assert top["v"] == top["x"]
        assert top["spring_force"] == pytest.approx(4.0 * v + 0.4 * top["x"], rel=1e-15)


def test_each_event_iteration_gets_a_fresh_zeroed_event_info(tmp_path):
    """end_stop changed here so that fmi2NewDiscreteStates writes no field of the event info: handed a fresh,
    zeroed structure each time, the event iteration ends at once and the run is that of the plain FMU (a
    structure reused from a call that needed another iteration would loop until the limit)."""
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMUs")
    source = tmp_path / "src" / "end_stop"
    source.mkdir(parents=True)
    for name in ("modelDescription.xml", "end_stop.c"):
        (source / name).write_bytes((ROOT / "examples" / "fmu" / "end_stop" / name).read_bytes())
    c = (source / "end_stop.c").read_text()
    (source / "end_stop.c").write_text("#define WRITE_NO_EVENT_INFO 1\n" + c)
    silent = FMU(fmu=str(build.build(source, tmp_path)), integrator="rk4", substeps=10, events="located")
    plain = FMU(fmu=str(build.build(ROOT / "examples" / "fmu" / "end_stop", tmp_path / "plain")), integrator="rk4",
                substeps=10, events="located")
    for k in range(30):
        silent.step(0.1 * k, 0.1, {"u": 0.7})
        plain.step(0.1 * k, 0.1, {"u": 0.7})
    assert silent.events_handled == plain.events_handled == 1
    assert silent.derivatives() == plain.derivatives()

"""The example FMUs of examples/fmu, built with examples/fmu/build.py and checked with FMPy (not with
cosim_bus): each passes FMPy's validation of its modelDescription.xml, and FMPy's simulation of it gives the
numbers of an exact solution (a closed form, a matrix exponential, the same Euler recursion) or of another
FMU with the same equations. The FMI calls FMPy's simulation does not make (a refused set of a discrete
input, FMU states, directional derivatives) are made through FMPy's FMU classes."""

from __future__ import annotations

import ctypes
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ..conftest import load_script

fmpy = pytest.importorskip("fmpy")

from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2EventInfo  # noqa: E402
from fmpy.fmi3 import FMU3Model, FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from scipy.linalg import expm  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ROOT / "examples" / "fmu"
build = load_script(SOURCES / "build.py", "example_fmus_build")

NEW = ["oscillator", "sine_source", "ports", "paper_a3", "oscillator_cs", "oscillator3_cs"]
#: FMI version and interface of each, as the tests expect them
KINDS = {"oscillator": ("2.0", "ModelExchange"), "sine_source": ("2.0", "ModelExchange"),
         "ports": ("2.0", "ModelExchange"), "paper_a3": ("3.0", "ModelExchange"),
         "oscillator_cs": ("2.0", "CoSimulation"), "oscillator3_cs": ("3.0", "CoSimulation")}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory) -> dict[str, Path]:
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMUs")
    out = tmp_path_factory.mktemp("fmus")
    return {name: build.build(SOURCES / name, out) for name in [*NEW, "paper_a"]}


def described(path: Path):
    """The model description, read with all of FMPy's checks."""
    return fmpy.read_model_description(str(path), validate=True, validate_variable_names=True,
                                       validate_model_structure=True)


def by_name(md) -> dict:
    return {v.name: v for v in md.modelVariables}


def signal(rows: list[tuple], **columns: type) -> np.ndarray:
    """An input signal for fmpy.simulate_fmu: rows of (time, value...) for the named columns."""
    return np.array(rows, dtype=[("time", np.float64), *columns.items()])


def oscillator_exact(t: np.ndarray, F: float, x0: float, v0: float, m: float = 1.0, k: float = 4.0,
                     c: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """x and v of m x'' = F - k x - c x' (underdamped), F constant, in closed form."""
    sigma, wd = c / (2 * m), math.sqrt(k / m - (c / (2 * m)) ** 2)
    e, xe = x0 - F / k, F / k
    a, b = e, (v0 + sigma * e) / wd
    decay = np.exp(-sigma * t)
    x = xe + decay * (a * np.cos(wd * t) + b * np.sin(wd * t))
    v = decay * ((b * wd - sigma * a) * np.cos(wd * t) - (a * wd + sigma * b) * np.sin(wd * t))
    return x, v


def oscillator_flow(t: float, z0: np.ndarray, ramp: bool = False, m: float = 1.0, k: float = 4.0,
                    c: float = 0.4) -> np.ndarray:
    """The oscillator's (x, v, F, F') after time t from z0 by the matrix exponential: F constant, or (ramp)
    changing at the constant rate F'."""
    A = np.array([[0, 1, 0, 0], [-k / m, -c / m, 1 / m, 0], [0, 0, 0, 1 if ramp else 0], [0, 0, 0, 0]])
    return expm(A * t) @ z0


# -- all of them ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NEW)
def test_each_fmu_passes_fmpys_validation_and_has_its_binary_where_fmpy_looks(fmus, name):
    path = fmus[name]
    assert validate_fmu(str(path)) == []
    md = described(path)
    version, kind = KINDS[name]
    assert md.fmiVersion == version
    assert (md.modelExchange is not None, md.coSimulation is not None) == (kind == "ModelExchange",
                                                                           kind == "CoSimulation")
    identifier = (md.modelExchange or md.coSimulation).modelIdentifier
    assert identifier == name
    # build.py's own platform folders against FMPy's: linux64 and the like for FMI 2, x86_64-linux for FMI 3
    folder = fmpy.platform if version == "2.0" else fmpy.platform_tuple
    assert build.platform_folder(version) == folder
    lib = f"binaries/{folder}/{identifier}{fmpy.sharedLibraryExtension}"
    assert lib in zipfile.ZipFile(path).namelist()


# -- oscillator (FMI 2.0 Model Exchange) ------------------------------------------------------------------
def test_oscillator_declares_the_state_as_output_and_the_derivatives_as_variables_of_their_own(fmus):
    md = described(fmus["oscillator"])
    v = by_name(md)
    assert [(n, v[n].valueReference) for n in ("x", "der(x)", "v", "der(v)", "F", "m", "k", "c")] == \
        [("x", 0), ("der(x)", 1), ("v", 2), ("der(v)", 3), ("F", 4), ("m", 5), ("k", 6), ("c", 7)]
    assert v["x"].causality == "output" and v["x"].initial == "exact"
    assert [(p, v[p].causality, v[p].variability, float(v[p].start)) for p in "mkc"] == \
        [("m", "parameter", "fixed", 1.0), ("k", "parameter", "fixed", 4.0), ("c", "parameter", "fixed", 0.4)]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md.outputs] == [("x", ["x"])]
    assert [(u.variable.name, u.variable.derivative.name, [d.name for d in u.dependencies])
            for u in md.derivatives] == [("der(x)", "x", ["v"]), ("der(v)", "v", ["x", "v", "F"])]
    assert [u.variable.name for u in md.initialUnknowns] == ["der(x)", "der(v)"]
    assert md.modelExchange.providesDirectionalDerivative


@pytest.mark.parametrize(("F", "params"), [(0.0, {}), (0.8, {"m": 1.5, "k": 9.0, "c": 0.6})])
def test_oscillator_simulates_to_the_damped_oscillator_in_closed_form(fmus, F, params):
    force = signal([(0.0, F), (10.0, F)], F=np.float64)
    r = fmpy.simulate_fmu(str(fmus["oscillator"]), stop_time=10, relative_tolerance=1e-10, output_interval=0.05,
                          input=force, start_values=params, output=["x", "v"])
    x, v = oscillator_exact(r["time"], F, 1.0, 0.0, **params)
    assert np.abs(r["x"] - x).max() < 1e-6 and np.abs(r["v"] - v).max() < 1e-6
    assert np.abs(r["x"]).max() > 0.3  # it moved


def test_oscillator_gives_its_partial_derivatives_and_keeps_its_parameters_after_initialization(fmus, tmp_path):
    md = described(fmus["oscillator"])
    fmu, log = _instantiate2(FMU2Model, md, fmpy.extract(str(fmus["oscillator"]), unzipdir=tmp_path / "o"))
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([5, 6], [2.0, 9.0])  # m, k, before initialization
        fmu.enterInitializationMode()
        fmu.setReal([4, 0, 2], [0.5, 0.25, -1.0])  # F, x, v
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
        # der(v) = (F - k x - c v) / m by x, v and F, der(x) = v by v and F, the output x by x
        DER_X, DER_V, X, V, F = 1, 3, 0, 2, 4
        assert fmu.getDirectionalDerivative([DER_V, DER_X, X], [X], [1.0]) == [-4.5, 0.0, 1.0]
        assert fmu.getDirectionalDerivative([DER_V, DER_X, X], [V], [1.0]) == [pytest.approx(-0.2), 1.0, 0.0]
        assert fmu.getDirectionalDerivative([DER_V, DER_X, X], [F], [1.0]) == [0.5, 0.0, 0.0]
        assert fmu.getDirectionalDerivative([DER_V], [X, F], [2.0, 1.0]) == [-9.0 + 0.5]
        assert fmu.getReal([DER_V, DER_X]) == [pytest.approx((0.5 - 9.0 * 0.25 + 0.4) / 2), -1.0]
        with pytest.raises(FMICallException):
            fmu.setReal([6], [1.0])  # k is fixed once initialization ended
        assert "m, k and c are parameters of variability fixed" in log[-1][1]
        assert fmu.getReal([6]) == [9.0]
    finally:
        fmu.terminate()
        fmu.freeInstance()


# -- sine_source (FMI 2.0 Model Exchange, no inputs) ------------------------------------------------------
@pytest.mark.parametrize("params", [{}, {"w": 3.0, "A": 0.5}])
def test_sine_source_simulates_to_a_sine(fmus, params):
    md = described(fmus["sine_source"])
    assert not [v for v in md.modelVariables if v.causality == "input"]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md.outputs] == [("y", ["p"])]
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md.derivatives] == \
        [("der(p)", ["q"]), ("der(q)", ["p"])]
    r = fmpy.simulate_fmu(str(fmus["sine_source"]), stop_time=6, relative_tolerance=1e-10, output_interval=0.05,
                          start_values=params)
    w, A = params.get("w", 2.0), params.get("A", 1.5)
    assert np.abs(r["y"] - A * np.sin(w * r["time"])).max() < 1e-6


# -- ports (FMI 2.0 Model Exchange: every kind of port, discrete inputs refused in continuous time) -------
def test_ports_declares_inputs_and_outputs_of_every_kind(fmus):
    md = described(fmus["ports"])
    v = by_name(md)
    kinds = {n: (v[n].type, v[n].causality, v[n].variability, v[n].valueReference)
             for n in ("u", "gain", "gear", "enable", "y", "count", "positive")}
    assert kinds == {"u": ("Real", "input", "continuous", 2), "gain": ("Real", "input", "discrete", 3),
                     "gear": ("Integer", "input", "discrete", 0), "enable": ("Boolean", "input", "discrete", 0),
                     "y": ("Real", "output", "continuous", 0), "count": ("Integer", "output", "discrete", 1),
                     "positive": ("Boolean", "output", "discrete", 1)}
    assert v["y"].valueReference == v["x"].valueReference  # y is an alias of the state x
    assert md.numberOfEventIndicators == 1
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md.derivatives] == \
        [("der(x)", ["x", "u", "gain", "gear", "enable"])]


def test_ports_with_cvode_locates_the_sign_change_of_x(fmus):
    # FMPy's CVode sets *all* inputs in its root function, in continuous-time mode, which this FMU refuses
    # for the discrete ones: they are given as start values here, only u as a signal
    r = fmpy.simulate_fmu(str(fmus["ports"]), stop_time=1, relative_tolerance=1e-10, output_interval=0.05,
                          input=signal([(0.0, 1.0), (1.0, 1.0)], u=np.float64), start_values={"gain": 2.0, "gear": 3},
                          output=["y", "count", "positive"])
    g = 2.0 * 3 * 1.0  # x' = g - x from x = -1
    assert np.abs(r["y"] - (g - (g + 1) * np.exp(-r["time"]))).max() < 1e-6
    flips = np.flatnonzero(np.diff(r["positive"].astype(int)))
    assert len(flips) == 1 and r["time"][flips[0]] == pytest.approx(math.log((g + 1) / g), abs=1e-8)
    assert list(r["count"][[0, -1]]) == [1, 2]  # the event iteration of initialization, then the sign change


def _ports_euler(h: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """The Euler recursion FMPy's Euler solver runs on ports for the inputs of the test below: times and x."""
    x, xs = -1.0, [-1.0]
    for n in range(round(t_end / h)):
        t = n * h  # the inputs hold from their change on
        if t < 1:
            gain, gear, enable = 1.0, 1, True
        elif t < 2:
            gain, gear, enable = 1.0, 2, True
        elif t < 3:
            gain, gear, enable = 1.0, 2, False
        else:
            gain, gear, enable = -1.0, 2, True
        x = x + h * ((gain * gear * 1.0 - x) if enable else -x)
        xs.append(x)
    return np.arange(len(xs)) * h, np.array(xs)


def test_ports_with_discrete_inputs_set_at_events(fmus):
    # gear 1 -> 2 at t = 1, enable off at t = 2, gain -1 and enable on at t = 3: FMPy sets them at these time
    # events only (and in initialization), with the Euler solver (whose steps set no discrete inputs)
    inputs = signal([(0, 1.0, 1.0, 1, True), (1, 1.0, 1.0, 2, True), (2, 1.0, 1.0, 2, False),
                     (3, 1.0, -1.0, 2, True), (4, 1.0, -1.0, 2, True)],
                    u=np.float64, gain=np.float64, gear=np.int32, enable=np.bool_)
    h = 1 / 64
    r = fmpy.simulate_fmu(str(fmus["ports"]), stop_time=4, solver="Euler", step_size=h, output_interval=h,
                          input=inputs, output=["y", "count", "positive", "gain", "gear", "enable"])
    last = np.r_[np.flatnonzero(np.diff(r["time"])), len(r) - 1]  # the last row of each time: after its event
    t, y = r["time"][last], r["y"][last]
    tt, xx = _ports_euler(h, 4.0)
    assert np.array_equal(t, tt) and np.abs(y - xx).max() < 1e-12
    assert np.array_equal(r["positive"][last], y > 0)
    crossings = [tt[i + 1] for i in np.flatnonzero(np.diff(np.sign(xx)))]
    assert len(crossings) == 2 and 0.5 < crossings[0] < 1 and 3 < crossings[1] < 3.5
    events = sorted([0.0, 1.0, 2.0, 3.0, *crossings])
    assert np.array_equal(r["count"][last], [sum(e <= ti for e in events) for ti in t])
    assert list(r["gear"][last][[0, -1]]) == [1, 2] and list(r["gain"][last][[0, -1]]) == [1.0, -1.0]


def test_ports_refuses_discrete_inputs_in_continuous_time_mode_and_logs_why(fmus, tmp_path):
    md = described(fmus["ports"])
    fmu, log = _instantiate2(FMU2Model, md, fmpy.extract(str(fmus["ports"]), unzipdir=tmp_path / "p"))
    U, GAIN, GEAR, ENABLE, DER_X = 2, 3, 0, 0, 1
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([GAIN, U], [2.0, 0.5])
        fmu.setInteger([GEAR], [3])
        fmu.exitInitializationMode()
        # the event iteration of initialization; the FMU leaves nextEventTime as the caller left it
        info = fmi2EventInfo(newDiscreteStatesNeeded=1, nextEventTimeDefined=1, nextEventTime=123.5)
        fmu.fmi2NewDiscreteStates(fmu.component, ctypes.byref(info))
        assert (info.newDiscreteStatesNeeded, info.nextEventTimeDefined, info.nextEventTime) == (0, 0, 123.5)
        fmu.setReal([GAIN], [2.5])  # event mode: allowed
        fmu.enterContinuousTimeMode()
        fmu.setReal([U], [0.25])  # a continuous input: allowed
        assert log == []
        for setter, vr, value, name in [(fmu.setReal, GAIN, 4.0, "gain"), (fmu.setInteger, GEAR, 5, "gear"),
                                        (fmu.setBoolean, ENABLE, False, "enable")]:
            with pytest.raises(FMICallException) as refused:
                setter([vr], [value])
            assert refused.value.status == 3  # fmi2Error
            status, message = log[-1]
            assert status == 3 and message.startswith("fmi2Set") and \
                f"{name}: a discrete input can be set only in instantiated, initialization or event mode" in message
            assert "continuous-time mode" in message
        assert len(log) == 3
        assert (fmu.getReal([GAIN]), fmu.getInteger([GEAR]), fmu.getBoolean([ENABLE])) == ([2.5], [3], [True])
        # der(x) = gain gear u - x: by u and by gain, with the values kept
        assert fmu.getDirectionalDerivative([DER_X], [U], [1.0]) == [2.5 * 3]
        assert fmu.getDirectionalDerivative([DER_X], [GAIN], [1.0]) == [3 * 0.25]
        fmu.enterEventMode()
        fmu.setReal([GAIN], [4.0])  # allowed again
        fmu.setBoolean([ENABLE], [False])
        assert (fmu.getReal([GAIN]), fmu.getBoolean([ENABLE])) == ([4.0], [False])
        assert len(log) == 3
    finally:
        fmu.terminate()
        fmu.freeInstance()


# -- paper_a3 (FMI 3.0 Model Exchange) --------------------------------------------------------------------
def test_paper_a3_declares_the_fmi3_model_structure(fmus):
    md = described(fmus["paper_a3"])
    assert md.guid == "{4f1e3b1c-8d2a-4c59-9a57-0c05130a0a06}"  # the instantiationToken
    # FMPy reads no providesDirectionalDerivatives of FMI 3.0: from the XML
    xml = ET.fromstring(zipfile.ZipFile(fmus["paper_a3"]).read("modelDescription.xml"))
    assert xml.find("ModelExchange").get("providesDirectionalDerivatives") == "true"
    v = by_name(md)
    assert v["time"].causality == "independent"
    assert all(v[n].type == "Float64" for n in v)
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md.outputs] == [("y", ["x1"])]
    assert [(u.variable.name, u.variable.derivative.name, [d.name for d in u.dependencies])
            for u in md.derivatives] == [("der(x1)", "x1", ["x2"]), ("der(x2)", "x2", ["x1", "x2", "x3", "u"]),
                                         ("der(x3)", "x3", ["x1", "x2"])]
    assert [u.variable.name for u in md.initialUnknowns] == ["der(x1)", "der(x2)", "der(x3)", "y"]


def test_paper_a3_simulates_as_paper_a_and_as_the_equations(fmus):
    # u piecewise constant, its jumps time events: FMPy's CVode sets a continuous input only at its output
    # points and events (not within its steps), so this is the input both FMUs see exactly
    levels = [(0.0, 3.0, 0.2), (3.0, 6.0, -0.4), (6.0, 10.0, 0.5)]
    u = signal([row for a, b, level in levels for row in ((a, level), (b, level))], u=np.float64)
    settings = {"stop_time": 10, "relative_tolerance": 1e-10, "output_interval": 0.1, "input": u}
    r3 = fmpy.simulate_fmu(str(fmus["paper_a3"]), **settings)
    r2 = fmpy.simulate_fmu(str(fmus["paper_a"]), **settings)
    assert np.array_equal(r3["time"], r2["time"]) and np.abs(r3["y"] - r2["y"]).max() < 1e-9
    # exact: x' = A x + b tan(u), by the matrix exponential of the system with tan(u) as a constant state
    A = np.array([[0, 1, 0, 0], [-1, -1, -1, 1], [1, 1, 0, 0], [0, 0, 0, 0]], dtype=float)
    exact, z = [], np.array([1.0, 1.0, 1.0, 0.0])
    for a, b, level in levels:
        z = np.r_[z[:3], math.tan(level)]
        inside = r3["time"][(r3["time"] >= a) & (r3["time"] < b if b < 10 else r3["time"] <= b)]
        exact += [(expm(A * (t - a)) @ z)[0] for t in inside]
        z = expm(A * (b - a)) @ z
    x1 = np.array(exact)
    rows = np.r_[np.flatnonzero(np.diff(r3["time"])), len(r3) - 1]  # one row per time (events at 3 and 6)
    assert np.abs(r3["y"][rows] - x1[rows]).max() < 1e-6
    assert np.abs(r3["y"]).max() > 0.5


def test_paper_a3_directional_derivatives_and_refusals_through_fmi3(fmus, tmp_path):
    md = described(fmus["paper_a3"])
    log: list[tuple[int, str]] = []
    fmu = FMU3Model(guid=md.guid, unzipDirectory=fmpy.extract(str(fmus["paper_a3"]), unzipdir=tmp_path / "a3"),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName="A3")
    fmu.instantiate(logMessage=lambda env, status, category, message: log.append((status, message.decode())))
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.setFloat64([7], [0.3])  # u
        fmu.exitInitializationMode()
        fmu.updateDiscreteStates()
        fmu.enterContinuousTimeMode()
        # der(x2) = -x1 - x2 - x3 + tan(u)
        assert fmu.getDirectionalDerivative([4], [7], [1.0]) == [pytest.approx(1 + math.tan(0.3) ** 2, rel=1e-15)]
        assert fmu.getDirectionalDerivative([4, 6, 2, 8], [5, 1], [1.0, 2.0]) == [-3.0, 2.0, 0.0, 2.0]
        assert fmu.getFloat64([4, 8]) == [pytest.approx(-3 + math.tan(0.3), rel=1e-15), 1.0]
        with pytest.raises(FMICallException):
            fmu.setFloat64([1], [0.0])  # x1 by fmi3SetFloat64 in continuous-time mode
        assert log[-1][0] == 3 and "a state's start value can be set only before initialization ends" in log[-1][1]
        with pytest.raises(FMICallException):
            fmu.setInt32([0], [1])  # no variable of that type
        assert "no variable of type Int32" in log[-1][1]
    finally:
        fmu.terminate()
        fmu.freeInstance()


# -- oscillator_cs and oscillator3_cs (Co-Simulation) -----------------------------------------------------
JUMP = 2.03  # off the output grid of 0.05: FMPy shortens a communication step to land on it


def _force_step() -> np.ndarray:
    return signal([(0.0, 0.0), (JUMP, 0.0), (JUMP, 1.5), (10.0, 1.5)], F=np.float64)  # 0, then 1.5


def _force_step_exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and v for _force_step from x = 1, v = 0."""
    x, v = oscillator_exact(t, 0.0, 1.0, 0.0)
    x2, v2 = (float(a[0]) for a in oscillator_exact(np.array([JUMP]), 0.0, 1.0, 0.0))
    later_x, later_v = oscillator_exact(t - JUMP, 1.5, x2, v2)
    return np.where(t <= JUMP, x, later_x), np.where(t <= JUMP, v, later_v)


@pytest.mark.parametrize("name", ["oscillator_cs", "oscillator3_cs"])
def test_cs_oscillator_steps_to_the_exact_solution_and_to_the_me_oscillator(fmus, name):
    md = described(fmus[name])
    cs = md.coSimulation
    assert cs.canHandleVariableCommunicationStepSize and cs.maxOutputDerivativeOrder == 0
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate  # FMPy's names for both versions
    assert sorted((u.variable.name, tuple(d.name for d in u.dependencies)) for u in md.outputs) == \
        [("spring_force", ("x", "v")), ("v", ("v",)), ("x", ("x",))]  # no output depends on F directly
    r = fmpy.simulate_fmu(str(fmus[name]), stop_time=10, output_interval=0.05, input=_force_step(),
                          output=["x", "v", "spring_force"])
    assert JUMP in r["time"] and len(set(np.round(np.diff(r["time"]), 12))) == 3  # steps of 0.05, 0.03, 0.02
    x, v = _force_step_exact(r["time"])
    assert np.abs(r["x"] - x).max() < 1e-9 and np.abs(r["v"] - v).max() < 1e-9
    assert np.abs(r["spring_force"] - (4.0 * r["x"] + 0.4 * r["v"])).max() < 1e-12
    me = fmpy.simulate_fmu(str(fmus["oscillator"]), stop_time=10, relative_tolerance=1e-10, output_interval=0.05,
                           input=_force_step(), output=["x"])
    me = me[np.r_[np.flatnonzero(np.diff(me["time"])), len(me) - 1]]  # one row per time (an event at JUMP)
    assert np.allclose(me["time"], r["time"]) and np.abs(me["x"] - r["x"]).max() < 1e-6


def test_oscillator_cs_ramps_an_input_given_with_its_derivative(fmus, tmp_path):
    # F = 0.5 t, given at each communication point with its derivative (fmi2SetRealInputDerivatives), or held.
    # Through FMU2Slave: FMPy 0.3.32's simulate_fmu(set_input_derivatives=True) fails here (it copies the
    # derivatives of the one input into a buffer of 9)
    md = described(fmus["oscillator_cs"])
    assert md.coSimulation.canInterpolateInputs
    times = np.arange(101) * 0.1
    exact = np.array([oscillator_flow(t, np.array([1.0, 0.0, 0.0, 0.5]), ramp=True)[:2] for t in times])
    errors = []
    for derivatives in (True, False):
        fmu, log = _instantiate2(FMU2Slave, md, fmpy.extract(str(fmus["oscillator_cs"]),
                                                             unzipdir=tmp_path / f"ramp{derivatives}"))
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            states = [fmu.getReal([0, 2])]
            for t in times[:-1]:
                fmu.setReal([4], [0.5 * t])
                if derivatives:
                    fmu.setRealInputDerivatives([4], [1], [0.5])
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.1)
                states.append(fmu.getReal([0, 2]))
            if derivatives:
                with pytest.raises(FMICallException):
                    fmu.setRealInputDerivatives([4], [2], [0.0])
                assert "derivatives of order 2 are not taken" in log[-1][1]
        finally:
            fmu.terminate()
            fmu.freeInstance()
        errors.append(np.abs(np.array(states) - exact).max())
    assert errors[0] < 1e-9 < 1e-3 < errors[1]  # ramped: RK4's error; held: the input's lag


@pytest.mark.parametrize("name", ["oscillator_cs", "oscillator3_cs"])
def test_cs_oscillator_restores_and_deserializes_its_state(fmus, name, tmp_path):
    md = described(fmus[name])
    fmi2 = md.fmiVersion == "2.0"
    unzipped = fmpy.extract(str(fmus[name]), unzipdir=tmp_path / name)
    log: list[tuple[int, str]] = []
    if fmi2:
        fmu, log = _instantiate2(FMU2Slave, md, unzipped)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        get, put, X, F, K = fmu.getReal, fmu.setReal, [0, 2], 4, 6
    else:
        fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=name, instanceName="osc")
        fmu.instantiate(logMessage=lambda env, status, category, message: log.append((status, message.decode())))
        fmu.enterInitializationMode(startTime=0.0)
        get, put, X, F, K = fmu.getFloat64, fmu.setFloat64, [1, 3], 5, 7
    try:
        put([F], [0.7])
        fmu.exitInitializationMode()

        def run(t0: float, n: int) -> list[list[float]]:
            out = []
            for i in range(n):
                put([F], [0.7 + 0.1 * i])
                fmu.doStep(currentCommunicationPoint=t0 + 0.1 * i, communicationStepSize=0.1)
                out.append(get(X))
            return out

        run(0.0, 5)
        state = fmu.getFMUState()
        first = run(0.5, 5)
        fmu.setFMUState(state)
        assert run(0.5, 5) == first  # the same numbers, bit for bit, from t = 0.5 again
        blob = fmu.serializeFMUState(state)
        fmu.freeFMUState(state)
        copy = fmu.deserializeFMUState(blob)
        fmu.setFMUState(copy)
        assert run(0.5, 5) == first
        fmu.freeFMUState(copy)
        with pytest.raises(FMICallException):
            put([K], [1.0])  # k is fixed once initialization ended
        assert log[-1][0] == 3 and "parameters of variability fixed" in log[-1][1]
        with pytest.raises(FMICallException):
            fmu.doStep(currentCommunicationPoint=0.3, communicationStepSize=0.1)  # not the FMU's time (1.0)
        assert "is not the FMU's time" in log[-1][1]
    finally:
        fmu.terminate()
        fmu.freeInstance()


# -- FMI 2.0 instances with a logger of the test's own ----------------------------------------------------
def _instantiate2(cls, md, unzipped):
    """An FMU2Model or FMU2Slave instantiated with a logger that keeps (status, message) of each log call."""
    log: list[tuple[int, str]] = []

    def logger(env, instance, status, category, message):
        log.append((status, message.decode()))

    kind = md.modelExchange if cls is FMU2Model else md.coSimulation
    fmu = cls(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=kind.modelIdentifier, instanceName="test")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmpy.fmi2.fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmpy.fmi2.fmi2CallbackFreeMemoryTYPE(fmpy.free)
    fmu.instantiate(callbacks=callbacks)  # the FMU copies the struct; fmu.callbacks keeps the functions alive
    return fmu, log

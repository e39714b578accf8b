"""FMI 2.0 Model Exchange FMUs as subsystems, for suppliers who ship their parts as FMUs.

In a system file::

    [[subsystem]]
    name = "A"
    source = "parts/evaporator.fmu"          # relative to the system file
    parameters = { integrator = "rk4", start = { x1 = 1.0 } }

or on the supplier's machine ``cosim serve parts/evaporator.fmu --name A`` (the parameters come with the
run). ``source = "cosim_bus.fmi:FMU"`` with a parameter ``fmu = "path"`` is the same, the path then being
the service's to resolve.
The FMU stays in the supplier's process: the coordinator sees its outputs and their derivatives only.

How the contract is met from what an FMU exposes:

* inputs and outputs are its ``causality="input"`` and ``"output"`` Real variables;
* the relative order q of an output is read off ``modelDescription.xml``: an output that is a continuous
  state (the same value reference) has y' = der(y); if that derivative is itself a state the chain goes
  on. q is the number of states in the chain, y..y^(q-1) their values, and y^(q) the derivative that ends
  it, evaluated at trial inputs without touching the states. An output that is not a state has q = 0.
  (Modelica tools write ``der(s) = v`` with v a state as an alias of v, which is what makes such chains.)
  When the model structure lists dependencies, y^(q) must depend on an input, else the FMU is refused;
* d y^(q) / d u comes from ``fmi2GetDirectionalDerivative`` when the FMU provides it and is named as the
  source (``source = "part.fmu"``); otherwise the coordinator takes central differences of y^(q);
* ``step`` integrates the FMU's continuous states with the chosen integrator (cosim_bus.integrators),
  calling ``fmi2GetDerivatives``. Held inputs are set once per step; polynomial inputs (the FMU declares
  ``input_order``, so the coordinator may send them) are set with ``fmi2SetReal`` at every time the FMU is
  evaluated at: the integrator's stages, the bisection's trial points, the end of the step and its events;
* ``save_state`` / ``restore_state`` keep time, states and what the event handling carries from step to
  step (the event indicators, the next time event), so a run can resume after the service restarts and a
  step can be repeated.

Events: an FMU with event indicators or time events is refused unless ``events = "located"`` (each event
is found inside the step, by bisection on the indicators, and handled where it happens) or ``"at-steps"``
(handled at the macro-step boundaries: an event inside a step takes effect at its end).

Limits, refused with a message when met: FMI 2.0 Model Exchange only (not Co-Simulation, not FMI 3.0);
binaries for this platform (``binaries/linux64/*.so``, ``darwin64/*.dylib`` or ``win64/*.dll``). Each
instance extracts the FMU into a directory of its own, so two instances never share the library's globals.
"""

from __future__ import annotations

import ctypes
import math
import platform
import shutil
import sys
import tempfile
import weakref
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import integrators
from .subsystem import MAX_INPUT_ORDER, Description, Input, Inputs, Output, Subsystem, derivative_name

__all__ = ["FMU", "fmu_class", "check_fmu", "inspect_fmu", "ModelDescription", "Variable", "read_model_description",
           "platform_folder"]

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of ``modelDescription.xml`` (Real ones carry ``start`` and ``derivative``)."""

    index: int  # 1-based, as ModelStructure refers to it
    name: str
    vr: int  # value reference
    causality: str
    variability: str
    kind: str  # Real, Integer, Boolean, String, Enumeration
    start: float | None = None
    derivative: int | None = None  # for der(x): the index of x
    unit: str = ""


@dataclass(frozen=True)
class ModelDescription:
    """What cosim_bus.fmi reads of an FMU's ``modelDescription.xml``."""

    fmi_version: str
    model_name: str
    guid: str
    model_identifier: str  # of the ModelExchange element; "" if the FMU has none
    event_indicators: int
    directional_derivatives: bool  # providesDirectionalDerivative of the ModelExchange element
    variables: tuple[Variable, ...]
    derivatives: tuple[int, ...]  # indices of der(x) in state order (ModelStructure/Derivatives)
    dependencies: Mapping[int, tuple[int, ...] | None]  # index -> indices it depends on (None: not listed)

    def variable(self, index: int) -> Variable:
        return self.variables[index - 1]

    @property
    def states(self) -> list[Variable]:
        """The continuous states, in the order of the state vector."""
        out = []
        for d in self.derivatives:
            x = self.variable(d).derivative
            if x is None:
                raise ValueError(f"ModelStructure/Derivatives lists {self.variable(d).name!r}, which declares "
                                 "no derivative attribute")
            out.append(self.variable(x))
        return out

    @property
    def inputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "input" and v.kind == "Real"]

    @property
    def outputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "output" and v.kind == "Real"]

    def problems(self) -> list[str]:
        """Why cosim_bus.fmi could not steer the outputs, from the model structure (empty: nothing found)."""
        out = []
        for y in self.outputs:
            chain, top = self.chain(y)
            deps = self.dependencies.get(top.index)
            if deps is None or any(self.variable(d).causality == "input" for d in deps):
                continue
            if chain:
                out.append(f"output {y.name!r}: y^({len(chain)}) = {top.name} depends on no input "
                           "(modelDescription.xml, ModelStructure); the coordinator could not steer it")
            else:
                out.append(f"output {y.name!r} is not a continuous state and depends on no input "
                           "(modelDescription.xml, ModelStructure): cosim_bus.fmi finds relative orders "
                           "through outputs that are states (the same value reference) and derivatives that "
                           "are states in turn")
        return out

    def chain(self, output: Variable) -> tuple[list[Variable], Variable]:
        """The states y, y', ..., y^(q-1) of an output and the variable holding y^(q) (q = 0: the output)."""
        states = self.states
        position = {x.vr: i for i, x in enumerate(states)}
        chain: list[Variable] = []
        top = output
        while top.vr in position and len(chain) <= len(states):
            i = position[top.vr]
            chain.append(states[i])
            top = self.variable(self.derivatives[i])
        return chain, top


def read_model_description(text: bytes | str) -> ModelDescription:
    """Parse ``modelDescription.xml``; ``ValueError`` saying what is wrong or unsupported."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"modelDescription.xml is not valid XML: {exc}") from None
    if root.tag != "fmiModelDescription":
        raise ValueError(f"modelDescription.xml has root element <{root.tag}>, not <fmiModelDescription>")
    version = root.get("fmiVersion", "")
    if not version.startswith("2."):
        raise ValueError(f"the FMU is FMI {version or '(no version)'}; cosim_bus.fmi loads FMI 2.0 FMUs")
    me = root.find("ModelExchange")
    variables = []
    for i, sv in enumerate(root.iterfind("ModelVariables/ScalarVariable"), start=1):
        typed = next(iter(sv), None)
        kind = typed.tag if typed is not None else ""
        try:
            vr = int(sv.get("valueReference", ""))
            raw = typed.get("start") if typed is not None else None
            start = (None if raw is None or kind == "String" else
                     float(raw in ("true", "1")) if kind == "Boolean" else float(raw))
            der = int(typed.get("derivative")) if typed is not None and typed.get("derivative") else None
        except ValueError:
            raise ValueError(f"ScalarVariable {i} ({sv.get('name')!r}) has a malformed valueReference, start "
                             "or derivative attribute") from None
        variables.append(Variable(index=i, name=sv.get("name", f"#{i}"), vr=vr,
                                  causality=sv.get("causality", "local"),
                                  variability=sv.get("variability", "continuous"), kind=kind, start=start,
                                  derivative=der, unit=(typed.get("unit", "") if typed is not None else "")))
    dependencies: dict[int, tuple[int, ...] | None] = {}
    derivatives = []
    for section in ("Outputs", "Derivatives"):
        for unknown in root.iterfind(f"ModelStructure/{section}/Unknown"):
            index = int(unknown.get("index", "0"))
            if not 1 <= index <= len(variables):
                raise ValueError(f"ModelStructure/{section} refers to variable {index}, which does not exist")
            deps = unknown.get("dependencies")
            dependencies[index] = tuple(int(d) for d in deps.split()) if deps is not None else None
            if section == "Derivatives":
                derivatives.append(index)
    return ModelDescription(fmi_version=version, model_name=root.get("modelName", ""), guid=root.get("guid", ""),
                            model_identifier=me.get("modelIdentifier", "") if me is not None else "",
                            event_indicators=int(root.get("numberOfEventIndicators", "0")),
                            directional_derivatives=me is not None
                            and me.get("providesDirectionalDerivative", "false") == "true",
                            variables=tuple(variables), derivatives=tuple(derivatives),
                            dependencies=dependencies)


def platform_folder() -> tuple[str, str]:
    """The FMI 2.0 binaries folder of this platform and its library suffix."""
    bits = "64" if sys.maxsize > 2**32 else "32"
    system = platform.system()
    if system == "Windows":
        return f"win{bits}", ".dll"
    if system == "Darwin":
        return f"darwin{bits}", ".dylib"
    return f"linux{bits}", ".so"


# -- the C API ---------------------------------------------------------------------------------------------
_Logger = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_Alloc = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
_Free = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
_StepFinished = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class _Callbacks(ctypes.Structure):
    _fields_ = [("logger", _Logger), ("allocateMemory", _Alloc), ("freeMemory", _Free),
                ("stepFinished", ctypes.c_void_p), ("componentEnvironment", ctypes.c_void_p)]


class _EventInfo(ctypes.Structure):
    _fields_ = [("newDiscreteStatesNeeded", ctypes.c_int), ("terminateSimulation", ctypes.c_int),
                ("nominalsOfContinuousStatesChanged", ctypes.c_int),
                ("valuesOfContinuousStatesChanged", ctypes.c_int), ("nextEventTimeDefined", ctypes.c_int),
                ("nextEventTime", ctypes.c_double)]


_P, _D, _I, _S = ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_size_t
_VRS, _REALS = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double)
_SIGNATURES = {  # name: argument types (every one returns fmi2Status)
    "fmi2SetupExperiment": (_P, _I, _D, _D, _I, _D),
    "fmi2EnterInitializationMode": (_P,),
    "fmi2ExitInitializationMode": (_P,),
    "fmi2Terminate": (_P,),
    "fmi2GetReal": (_P, _VRS, _S, _REALS),
    "fmi2SetReal": (_P, _VRS, _S, _REALS),
    "fmi2SetInteger": (_P, _VRS, _S, ctypes.POINTER(ctypes.c_int)),
    "fmi2SetBoolean": (_P, _VRS, _S, ctypes.POINTER(ctypes.c_int)),
    "fmi2NewDiscreteStates": (_P, ctypes.POINTER(_EventInfo)),
    "fmi2EnterContinuousTimeMode": (_P,),
    "fmi2CompletedIntegratorStep": (_P, _I, ctypes.POINTER(_I), ctypes.POINTER(_I)),
    "fmi2SetTime": (_P, _D),
    "fmi2SetContinuousStates": (_P, _REALS, _S),
    "fmi2GetContinuousStates": (_P, _REALS, _S),
    "fmi2GetDerivatives": (_P, _REALS, _S),
    "fmi2EnterEventMode": (_P,),
    "fmi2GetEventIndicators": (_P, _REALS, _S),
    "fmi2GetDirectionalDerivative": (_P, _VRS, _S, _VRS, _S, _REALS, _REALS),
}


class _Library:
    """The FMU's shared library with the FMI 2.0 Model Exchange functions cosim_bus.fmi calls."""

    def __init__(self, path: Path) -> None:
        try:
            self.dll = ctypes.CDLL(str(path))
        except OSError as exc:
            raise ValueError(f"cannot load the FMU's library {path.name}: {exc}") from None
        self.functions = {}
        for name, args in (*_SIGNATURES.items(), ("fmi2Instantiate", None), ("fmi2FreeInstance", None)):
            try:
                fn = getattr(self.dll, name)
            except AttributeError:
                raise ValueError(f"the FMU's library {path.name} does not export {name}") from None
            if args is not None:
                fn.argtypes, fn.restype = args, ctypes.c_int
            self.functions[name] = fn
        inst = self.functions["fmi2Instantiate"]
        inst.argtypes = (ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                         ctypes.POINTER(_Callbacks), ctypes.c_int, ctypes.c_int)
        inst.restype = ctypes.c_void_p
        self.functions["fmi2FreeInstance"].argtypes, self.functions["fmi2FreeInstance"].restype = (_P,), None


def _log(env: int | None, instance: bytes | None, status: int, category: bytes | None, message: bytes | None) -> None:
    """The FMU's log lines go to the service's output (its log file under ``cosim run``)."""
    text = (message or b"").decode(errors="replace")
    print(f"FMU {(instance or b'').decode(errors='replace')} [{_STATUS[status] if 0 <= status < 6 else status}] "
          f"{text}", file=sys.stderr, flush=True)


_LIBC = ctypes.CDLL(None) if sys.platform != "win32" else ctypes.cdll.msvcrt


class FMU(Subsystem):
    """An FMI 2.0 Model Exchange FMU as a subsystem (see the module docstring).

    Parameters
    ----------
    fmu
        Path of the ``.fmu`` file (relative to the service's working directory; under ``cosim run``, the
        system file's directory).
    integrator
        ``euler``, ``heun`` or ``rk4``, applied to the FMU's continuous states each step.
    substeps
        Integrator steps per macro step.
    start
        Start values to set before initialization, by variable name (parameters, states, inputs): numbers
        for Real variables, integers for Integer and Enumeration ones, true or false for Boolean ones.
    events
        ``"refuse"`` (the default): an FMU with event indicators or time events is refused.
        ``"at-steps"``: events are handled at the macro-step boundaries: after each step, a sign change of
        an event indicator, a time event passed or the FMU's own request starts an event iteration there
        (an event inside a step takes effect at its end, as with any fixed-step integrator).
        ``"located"``: an event inside a step is found (a time event, or an indicator's sign change by
        bisection) and handled where it happens, and the step goes on from there.
    """

    def __init__(self, fmu: str = "", integrator: str = "euler", substeps: int = 1,
                 start: Mapping[str, float | int | bool] | None = None, events: str = "refuse") -> None:
        if not fmu:
            raise ValueError('fmu: give the path of an FMI 2.0 Model Exchange FMU (parameters = { fmu = "part.fmu" })')
        path = Path(fmu)
        if not path.is_file():
            raise ValueError(f"fmu: {path} does not exist (relative paths start at {Path.cwd()})")
        self._integrate = integrators.get_integrator(integrator)
        if not (isinstance(substeps, int) and not isinstance(substeps, bool) and substeps >= 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self._substeps = substeps
        self._dir = Path(tempfile.mkdtemp(prefix="cosim-fmu-"))
        self._finalizer = weakref.finalize(self, shutil.rmtree, self._dir, True)
        try:
            with zipfile.ZipFile(path) as z:
                z.extractall(self._dir)
        except zipfile.BadZipFile:
            raise ValueError(f"fmu: {path} is not an FMU (not a zip archive)") from None
        xml = self._dir / "modelDescription.xml"
        if not xml.is_file():
            raise ValueError(f"fmu: {path} holds no modelDescription.xml")
        md = self.model = read_model_description(xml.read_bytes())
        if not md.model_identifier:
            raise ValueError(f"fmu: {path.name} is not a Model Exchange FMU (no <ModelExchange> element); "
                             "cosim_bus.fmi needs Model Exchange to evaluate derivatives at trial inputs")
        if events not in ("refuse", "at-steps", "located"):
            raise ValueError(f'events must be "refuse", "at-steps" or "located", got {events!r}')
        self._events = events
        if md.event_indicators and events == "refuse":
            raise ValueError(f"fmu: {path.name} has {md.event_indicators} event indicator"
                             f"{'s' if md.event_indicators > 1 else ''}: {_EVENTS_HINT}")
        folder, suffix = platform_folder()
        lib = self._dir / "binaries" / folder / f"{md.model_identifier}{suffix}"
        if not lib.is_file():
            binaries = self._dir / "binaries"
            have = sorted(p.name for p in binaries.iterdir()) if binaries.is_dir() else []
            raise ValueError(f"fmu: {path.name} has no binary for this platform ({folder}/{lib.name}); it has: "
                             f"{', '.join(have) or 'no binaries'}")
        self._inputs, self._outputs = md.inputs, md.outputs
        if not self._outputs:
            raise ValueError(f"fmu: {path.name} has no Real output")
        self._chains = {out.name: md.chain(out) for out in self._outputs}
        problems = md.problems()
        if problems:
            raise ValueError(f"fmu: {problems[0]}")
        self._n = len(md.states)
        self._lib = _Library(lib)
        self._f = self._lib.functions
        self._callbacks = _Callbacks(_Logger(_log), ctypes.cast(_LIBC.calloc, _Alloc), ctypes.cast(_LIBC.free, _Free),
                                     None, None)
        resources = (self._dir / "resources").as_uri()
        self._c = self._f["fmi2Instantiate"](path.stem.encode(), 0, md.guid.encode(), resources.encode(),
                                             ctypes.byref(self._callbacks), 0, 0)
        if not self._c:
            raise ValueError(f"fmu: {path.name}: fmi2Instantiate failed (the FMU's log lines, if any, are in "
                             "this service's output)")
        self._finalizer.detach()
        self._finalizer = weakref.finalize(self, _release, self._f, self._c, self._dir)
        # buffers for the calls of every step
        self._in_vrs = (ctypes.c_uint * len(self._inputs))(*[v.vr for v in self._inputs])
        self._in_vals = (ctypes.c_double * len(self._inputs))()
        chain_vrs = [x.vr for out in self._outputs for x in self._chains[out.name][0]]
        self._d_vrs = (ctypes.c_uint * len(chain_vrs))(*chain_vrs)
        self._d_vals = (ctypes.c_double * len(chain_vrs))()
        self._top_vrs = (ctypes.c_uint * len(self._outputs))(*[self._chains[o.name][1].vr for o in self._outputs])
        self._top_vals = (ctypes.c_double * len(self._outputs))()
        self._x = (ctypes.c_double * self._n)()
        self._trial_x = (ctypes.c_double * self._n)()  # states at the integrator's stages and the bisection
        self._dx = (ctypes.c_double * self._n)()
        self._t = 0.0
        self._poly: Inputs | None = None  # during a step with polynomial inputs: they, set at each evaluation
        self._call("fmi2SetupExperiment", self._c, 0, 0.0, 0.0, 0, 0.0)
        by_name = {v.name: v for v in md.variables}
        for name, value in (start or {}).items():
            var = by_name.get(name)
            if var is None:
                raise ValueError(f"start: the FMU has no variable {name!r}")
            self._set_start(var, value)
        self._call("fmi2EnterInitializationMode", self._c)
        self._call("fmi2ExitInitializationMode", self._c)
        self._n_ev = md.event_indicators
        self._z = (ctypes.c_double * self._n_ev)()
        self._next_event: float | None = None
        self.events_handled = 0
        self._settle()  # the event iteration that ends initialization
        if self._next_event is not None and events == "refuse":
            raise ValueError(f"fmu: {path.name} schedules a time event at t = {self._next_event:g}: {_EVENTS_HINT}")
        self._call("fmi2GetContinuousStates", self._c, self._x, self._n)

    # -- FMI calls -------------------------------------------------------------------------------------
    def _call(self, name: str, *args: object) -> None:
        status = self._f[name](*args)
        if status >= 2:  # fmi2Discard (the values are not valid), fmi2Error, fmi2Fatal
            raise RuntimeError(f"the FMU's {name} returned fmi2{_STATUS[status] if status < 6 else status} "
                               "(its log lines, if any, are in this service's output)")

    def _settle(self) -> None:
        """Iterate the FMU's discrete states (it is in event mode), then return to continuous time."""
        info = _EventInfo(newDiscreteStatesNeeded=1)
        for _ in range(100):
            self._call("fmi2NewDiscreteStates", self._c, ctypes.byref(info))
            if info.terminateSimulation:
                raise RuntimeError(f"the FMU asked to terminate the simulation at t = {self._t:g}")
            if not info.newDiscreteStatesNeeded:
                break
        else:
            raise RuntimeError(f"the FMU did not settle its discrete states in 100 iterations at t = {self._t:g}")
        self._call("fmi2EnterContinuousTimeMode", self._c)
        if info.valuesOfContinuousStatesChanged:
            self._call("fmi2GetContinuousStates", self._c, self._x, self._n)
        self._next_event = float(info.nextEventTime) if info.nextEventTimeDefined else None
        if self._n_ev:
            self._call("fmi2GetEventIndicators", self._c, self._z, self._n_ev)

    def _event(self) -> None:
        """An event at the current time: event mode, the event iteration, continuous time again."""
        self._call("fmi2EnterEventMode", self._c)
        self._settle()
        self.events_handled += 1

    def _set_start(self, var: Variable, value: object) -> None:
        """Set the start value of a Real, Integer, Enumeration or Boolean variable (before initialization)."""
        what = f"start value {value!r} of {var.name!r}"
        if var.kind == "Real" and isinstance(value, int | float) and not isinstance(value, bool):
            setter, array = "fmi2SetReal", (ctypes.c_double * 1)(float(value))
        elif var.kind in ("Integer", "Enumeration") and isinstance(value, int) and not isinstance(value, bool):
            setter, array = "fmi2SetInteger", (ctypes.c_int * 1)(value)
        elif var.kind == "Boolean" and isinstance(value, bool):
            setter, array = "fmi2SetBoolean", (ctypes.c_int * 1)(int(value))
        else:
            expected = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
                        "Boolean": "true or false"}.get(var.kind)
            raise ValueError(f"start: {var.name!r} is a {var.kind} variable" +
                             (f"; give {expected}, not {value!r}" if expected else ", which cannot be set here"))
        status = self._f[setter](self._c, (ctypes.c_uint * 1)(var.vr), 1, array)
        if status >= 2:
            raise ValueError(f"the FMU refused the {what} ({setter} returned fmi2{_STATUS[status]})")

    def _set_inputs(self, u: Mapping[str, float]) -> None:
        vals = self._in_vals
        for i, v in enumerate(self._inputs):
            vals[i] = u[v.name]
        if self._inputs:
            self._call("fmi2SetReal", self._c, self._in_vrs, len(self._inputs), vals)

    def _set_trial(self, t: float, x: np.ndarray) -> None:
        """Time and states (and polynomial inputs) for an evaluation that is not (yet) the FMU's state."""
        if self._poly is not None:
            self._set_inputs(self._poly.at(t))
        self._call("fmi2SetTime", self._c, t)
        self._trial_x[:] = x.tolist()
        self._call("fmi2SetContinuousStates", self._c, self._trial_x, self._n)

    def _rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        self._set_trial(t, x)
        self._call("fmi2GetDerivatives", self._c, self._dx, self._n)
        return np.array(self._dx[:], dtype=float)

    # -- the subsystem contract ------------------------------------------------------------------------
    def describe(self) -> Description:
        return Description(inputs=[Input(v.name, v.unit) for v in self._inputs],
                           outputs=[Output(o.name, len(self._chains[o.name][0]), o.unit) for o in self._outputs],
                           input_order=MAX_INPUT_ORDER if self._inputs else 0)

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        self._set_inputs(u)  # held inputs: once for the step (a plain mapping is held too)
        self._poly = u if isinstance(u, Inputs) and u.order > 0 and self._inputs else None
        try:
            self._step(t, dt)
        finally:
            self._poly = None

    def _step(self, t: float, dt: float) -> None:
        t0, x0, span = t, np.array(self._x[:], dtype=float), dt  # what is left of the step
        for _ in range(_MAX_EVENTS_PER_STEP):
            x1 = self._advance(t0, x0, span, dt)
            if self._events != "located":
                break
            h = self._first_event(t0, x0, span, dt, x1)
            if h is None:
                break
            self._commit(t0 + h, self._advance(t0, x0, h, dt))  # up to just past the event, and handle it there
            self._event()
            t0, x0, span = self._t, np.array(self._x[:], dtype=float), span - h
        else:
            raise RuntimeError(f"more than {_MAX_EVENTS_PER_STEP} events in the step from t = {t:g}: the FMU's "
                               "modes chatter; try events = \"at-steps\" or a smaller dt")
        event = self._commit(t + dt, x1)
        if self._events == "refuse":
            if event:
                raise RuntimeError(f"the FMU asked for event handling at t = {self._t:g}: {_EVENTS_HINT}")
            return
        crossed = False
        if self._n_ev:
            before = self._z[:]
            self._call("fmi2GetEventIndicators", self._c, self._z, self._n_ev)
            crossed = _crossed(before, self._z[:])
        passed = self._next_event is not None and self._t >= self._next_event
        if event or crossed or passed:
            self._event()

    def _advance(self, t0: float, x0: np.ndarray, h: float, dt: float) -> np.ndarray:
        """The states at t0 + h from x0 at t0 (the integrator's steps as for a whole macro step, in proportion)."""
        n = max(1, math.ceil(self._substeps * h / dt - 1e-9))
        return integrators.substeps(self._integrate, self._rhs, t0, x0, h, n)

    def _commit(self, t: float, x: np.ndarray) -> bool:
        """Make (t, x) the FMU's state and end the integrator step; whether the FMU asks for an event."""
        if self._poly is not None:
            self._set_inputs(self._poly.at(t))  # the inputs at t, for the event handling there
        self._t = t
        self._call("fmi2SetTime", self._c, t)
        self._x = (ctypes.c_double * self._n)(*x.tolist())
        self._call("fmi2SetContinuousStates", self._c, self._x, self._n)
        event, terminate = ctypes.c_int(0), ctypes.c_int(0)
        self._call("fmi2CompletedIntegratorStep", self._c, 1, ctypes.byref(event), ctypes.byref(terminate))
        if terminate.value:
            raise RuntimeError(f"the FMU asked to terminate the simulation at t = {t:g}")
        return bool(event.value)

    def _indicators_at(self, t: float, x: np.ndarray) -> list[float]:
        self._set_trial(t, x)
        z = (ctypes.c_double * self._n_ev)()
        self._call("fmi2GetEventIndicators", self._c, z, self._n_ev)
        return z[:]

    def _first_event(self, t0: float, x0: np.ndarray, span: float, dt: float, x1: np.ndarray) -> float | None:
        """How long after t0 the first event before t0 + span comes (a time event, or an indicator's sign
        change, located by bisection to 1e-12 of dt); None if none does."""
        z0 = self._z[:]
        hi, timed = span, False
        if self._next_event is not None and t0 < self._next_event < t0 + span:
            hi, timed = self._next_event - t0, True
        x_hi = self._advance(t0, x0, hi, dt) if timed else x1
        if not (self._n_ev and _crossed(z0, self._indicators_at(t0 + hi, x_hi))):
            return hi if timed else None
        lo = 0.0
        while hi - lo > 1e-12 * dt:
            mid = 0.5 * (lo + hi)
            if _crossed(z0, self._indicators_at(t0 + mid, self._advance(t0, x0, mid, dt))):
                hi = mid
            else:
                lo = mid
        return hi

    def derivatives(self) -> dict[str, list[float]]:
        if len(self._d_vals):
            self._call("fmi2GetReal", self._c, self._d_vrs, len(self._d_vals), self._d_vals)
        values = self._d_vals[:]
        out, i = {}, 0
        for o in self._outputs:
            q = len(self._chains[o.name][0])
            out[o.name] = values[i:i + q]
            i += q
        return out

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        self._set_inputs(u)  # the states are untouched; the next step sets its own inputs
        self._call("fmi2GetReal", self._c, self._top_vrs, len(self._outputs), self._top_vals)
        return {o.name: v for o, v in zip(self._outputs, self._top_vals[:])}

    def _directional_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        """d y^(q) / d u at the trial inputs, from ``fmi2GetDirectionalDerivative`` (one input at a time)."""
        self._set_inputs(u)
        n_out = len(self._outputs)
        seed, column = (ctypes.c_double * 1)(1.0), (ctypes.c_double * n_out)()
        out: dict[str, dict[str, float]] = {o.name: {} for o in self._outputs}
        for v in self._inputs:
            self._call("fmi2GetDirectionalDerivative", self._c, self._top_vrs, n_out,
                       (ctypes.c_uint * 1)(v.vr), 1, seed, column)
            for o, value in zip(self._outputs, column[:]):
                out[o.name][v.name] = value
        return out

    def save_state(self) -> bytes:
        """Time, states, event indicators (the reference for the next sign change), the next time event (NaN:
        none) and the count of events handled."""
        nxt = math.nan if self._next_event is None else self._next_event
        return np.array([self._t, *self._x[:], *self._z[:], nxt, self.events_handled], dtype=float).tobytes()

    def restore_state(self, data: bytes) -> None:
        saved = np.frombuffer(data, dtype=float)
        n, size = self._n, self._n + self._n_ev + 3
        if saved.size not in (size, n + 1):  # n + 1: time and states only, as saved before
            raise ValueError(f"a saved state of this FMU holds {size} numbers, got {saved.size}")
        self._t = float(saved[0])
        self._x = (ctypes.c_double * n)(*saved[1:n + 1].tolist())
        self._call("fmi2SetTime", self._c, self._t)
        self._call("fmi2SetContinuousStates", self._c, self._x, n)
        if self._events != "refuse":  # modes follow from the restored states (discrete states are not saved)
            self._event()
        if saved.size == size:  # as they were, not as this event iteration (at other inputs) makes them
            self._z[:] = saved[n + 1:n + 1 + self._n_ev].tolist()
            nxt = float(saved[-2])
            self._next_event = None if math.isnan(nxt) else nxt
            self.events_handled = int(saved[-1])


def fmu_class(path: Path, md: ModelDescription) -> type[FMU]:
    """The subsystem class of one FMU file (what ``source = "part.fmu"`` names), of model description ``md``
    (from :func:`check_fmu`): :class:`FMU` with ``fmu`` fixed to ``path``; the system file passes the other
    parameters. When the FMU provides directional derivatives, the class offers d y^(q) / d u from them
    (``top_jacobian``)."""

    class BoundFMU(FMU):
        def __init__(self, integrator: str = "euler", substeps: int = 1,
                     start: Mapping[str, float | int | bool] | None = None, events: str = "refuse") -> None:
            super().__init__(fmu=str(path), integrator=integrator, substeps=substeps, start=start, events=events)

    if md.directional_derivatives:
        BoundFMU.top_jacobian = FMU._directional_jacobian  # type: ignore[method-assign]
    BoundFMU.__name__ = BoundFMU.__qualname__ = f"FMU[{path.name}]"
    BoundFMU.__module__ = __name__
    return BoundFMU


def check_fmu(path: Path) -> tuple[ModelDescription | None, list[str], list[str]]:
    """The model description of the FMU at ``path``, the names of its files, and what its files alone show
    cannot work (each to be read after the file's name; empty: nothing). Nothing is loaded or run."""
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            md = read_model_description(z.read("modelDescription.xml"))
    except zipfile.BadZipFile:
        return None, [], ["it is not an FMU (not a zip archive)"]
    except KeyError:
        return None, [], ["it holds no modelDescription.xml"]
    except ValueError as exc:
        return None, [], [str(exc)]
    folder, suffix = platform_folder()
    problems = []
    if not md.model_identifier:
        problems.append("it is not a Model Exchange FMU (no <ModelExchange> element)")
    elif f"binaries/{folder}/{md.model_identifier}{suffix}" not in names:
        problems.append(f"it has no binary for this platform ({folder}/{md.model_identifier}{suffix})")
    if not md.outputs:
        problems.append("it has no Real output")
    return md, names, problems + md.problems()


def inspect_fmu(path: Path, name: str | None = None) -> tuple[str, list[str]]:
    """What cosim_bus.fmi makes of the FMU at ``path``, from its files alone (nothing is loaded or run): a
    report with a ``[[subsystem]]`` table to start from, and the reasons it would be refused (as
    :func:`check_fmu`)."""
    md, names, problems = check_fmu(path)
    if md is None:
        return "", problems
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                        and n.split("/")[1]})
    kind = f"Model Exchange ({md.model_identifier})" if md.model_identifier else "no Model Exchange"
    parameters = [_start_text(v) for v in md.variables if v.causality == "parameter"]
    states = [f"{x.name} = {x.start:g}" if x.start is not None else x.name for x in md.states]
    lines = [f"{path.name}: {md.model_name or '?'}, FMI {md.fmi_version} {kind}; binaries: "
             f"{', '.join(platforms) or 'none'}",
             f"  inputs: {', '.join(v.name for v in md.inputs) or 'none'}",
             f"  parameters (set with start = {{ ... }}): {', '.join(parameters)}" if parameters else
             '  parameters: none (no variable of causality "parameter" in modelDescription.xml)']
    if states:
        lines.append(f"  start values of the states (set with start = {{ ... }}): {', '.join(states)}")
    lines.append("  outputs:")
    orders = {}
    for y in md.outputs:
        chain, top = md.chain(y)
        orders[y.name] = len(chain)
        steps = [f"{derivative_name(y.name, k)} = {x.name}" for k, x in enumerate(chain)]
        deps = md.dependencies.get(top.index)
        on = "" if deps is None else " (depends on " + (", ".join(
            md.variable(d).name for d in deps if md.variable(d).causality == "input") or "no input") + ")"
        steps.append(f"{derivative_name(y.name, len(chain))} = {top.name}{on}" if chain else f"{y.name} itself{on}")
        lines.append(f"    {y.name}  relative order {len(chain)}: " + ", ".join(steps))
    events = (f"{md.event_indicators} event indicator{'s' if md.event_indicators != 1 else ''} "
              '(needs events = "located" or "at-steps")' if md.event_indicators else "no event indicators")
    n = len(md.derivatives)
    lines.append(f"  {n} continuous state{'s' if n != 1 else ''}, {events}; directional derivatives: "
                 f"{'yes' if md.directional_derivatives else 'no'}")
    params = 'parameters = { integrator = "rk4"' + (', events = "located"' if md.event_indicators else "") + " }"
    inputs = ", ".join(f'{v.name} = "..."' for v in md.inputs)
    lines += ["as a subsystem of a system file:", "  [[subsystem]]",
              f'  name = "{name or md.model_name or path.stem}"', f'  source = "{path.name}"', f"  {params}",
              f"  inputs = {{ {inputs} }}" if inputs else "  # (no inputs)",
              "  orders = { " + ", ".join(f"{k} = {v}" for k, v in orders.items()) + " }"]
    return "\n".join(lines), problems


def _start_text(v: Variable) -> str:
    if v.start is None:
        return f"{v.name} ({v.kind})"
    value = ("true" if v.start else "false") if v.kind == "Boolean" else f"{v.start:g}"
    return f"{v.name} = {value} ({v.kind})"


_MAX_EVENTS_PER_STEP = 100
_EVENTS_HINT = ('set parameters.events = "located" (each event found inside the step and handled where it '
                'happens) or "at-steps" (events handled at the macro-step boundaries)')


def _crossed(before: list[float], after: list[float]) -> bool:
    """Whether an event indicator changed sign."""
    return any((a > 0) != (b > 0) for a, b in zip(before, after))


def _release(functions: Mapping[str, object], component: int, directory: Path) -> None:
    """End an FMU instance and delete its extracted files."""
    try:
        functions["fmi2Terminate"](component)  # type: ignore[operator]
        functions["fmi2FreeInstance"](component)  # type: ignore[operator]
    finally:
        shutil.rmtree(directory, ignore_errors=True)

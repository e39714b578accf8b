"""A Model Exchange FMU (FMI 2.0 or 3.0) as a subsystem: cosim-bus integrates its states.

How the contract is met (see also ``examples/fmu/README.md``):

* inputs are the FMU's inputs that can take part: Real ones of continuous variability are set at every
  time the FMU is evaluated at; discrete-variability, Integer, Boolean and Enumeration ones are held over
  the step and set in event mode at the step's start when they change (the standard allows no other time);
* outputs are its Real, Integer, Boolean and Enumeration outputs; the relative order q of a Real one and how
  y .. y^(q) are had come from the model structure (:class:`cosim_bus.fmi.model.Chain`): states, variables,
  and derivatives along the states' flow (a directional derivative when the FMU provides them, else central
  differences along the flow). An output that depends on no input (a source, or one only recorded or fed to
  an ordinary link) has order 0, or what the ``orders`` parameter asks for. Integer, Boolean and Enumeration
  outputs have order 0;
* ``top(u)`` sets the trial inputs and reads y^(q) with the states untouched; d y^(q)/du comes from the FMU's
  directional derivatives when it provides them and is named as the source;
* ``step`` integrates the states with the chosen integrator (:mod:`cosim_bus.integrators`) and handles
  events where they happen (``events = "located"``) or at the
  step's end (``"at-steps"``);
* ``save_state`` / ``restore_state`` keep time, states and what the event handling carries.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .. import integrators
from ..subsystem import MAX_INPUT_ORDER, Description, Input, Inputs, Output, Subsystem
from .archive import check_fmu, open_instance
from .instance import Instance, reals, refs
from .model import Chain, ModelDescription, Variable

__all__ = ["FMU", "EVENTS_HINT", "MAX_EVENTS_PER_STEP", "check_orders", "coerce_start"]

MAX_EVENTS_PER_STEP = 100
EVENTS_HINT = ('set parameters.events = "located" (each event found inside the step and handled where it '
               'happens) or "at-steps" (events handled at the macro-step boundaries)')
_EPS = float(np.finfo(float).eps)

F = TypeVar("F", bound=Callable[..., Any])


def translated(method: F) -> F:
    """A contract method whose failing FMU call becomes a RuntimeError naming the FMU, the call and its log."""

    @functools.wraps(method)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return method(self, *args, **kwargs)
        except (RuntimeError, ValueError):
            raise
        except Exception as exc:  # FMPy's FMICallException, ctypes errors
            raise self._inst.failure(exc) from None

    return wrapper  # type: ignore[return-value]


def coerce_start(var: Variable, value: object) -> float | int | bool:
    """A start value for ``var`` from a system file's value; ValueError naming what was expected."""
    if var.kind == "Real" and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if var.kind in ("Integer", "Enumeration") and isinstance(value, int) and not isinstance(value, bool):
        return value
    if var.kind == "Boolean" and isinstance(value, bool):
        return value
    expected = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
                "Boolean": "true or false"}.get(var.kind)
    raise ValueError(f"start: {var.name!r} is a {var.kind} variable" +
                     (f"; give {expected}, not {value!r}" if expected else ", which cannot be set here"))


def check_orders(md: ModelDescription, orders: Mapping[str, int] | None) -> dict[str, int]:
    """The ``orders`` parameter checked: only Real outputs that depend on no input, orders 0..4."""
    out: dict[str, int] = {}
    names = {v.name: v for v in md.outputs}
    for name, q in (orders or {}).items():
        var = names.get(name)
        if var is None:
            raise ValueError(f"orders: the FMU has no output {name!r} (outputs: {', '.join(names) or 'none'})")
        if isinstance(q, bool) or not isinstance(q, int) or not 0 <= q <= MAX_INPUT_ORDER:
            raise ValueError(f"orders: {name!r} must be an int from 0 to {MAX_INPUT_ORDER}, got {q!r}")
        if var.kind != "Real" and q:
            raise ValueError(f"orders: {name!r} is a {var.kind} output, which has order 0")
        chain = md.chain(var)
        if chain.order is not None:
            raise ValueError(f"orders: output {name!r} depends on {', '.join(chain.inputs) or 'an input'} with "
                             f"relative order {chain.order}, which the model structure fixes; orders sets the "
                             "order of outputs that depend on no input")
        out[name] = q
    return out


class FMU(Subsystem):
    """A Model Exchange FMU (FMI 2.0 or 3.0) as a subsystem (see the module docstring).

    Parameters
    ----------
    fmu
        Path of the ``.fmu`` file (relative to the service's working directory; under ``cosim run``, the
        system file's directory).
    integrator
        ``euler``, ``heun`` or ``rk4`` (fixed steps, ``substeps`` per macro step), or ``cvode``: FMPy's CVode
        (BDF, variable step and order, Newton with a dense Jacobian), for the stiff models tools export;
        restarted at every macro step from the states it starts from.
    substeps
        Integrator steps per macro step (fixed-step integrators).
    start
        Start values to set before initialization, by variable name (parameters, states, inputs): numbers
        for Real variables, integers for Integer and Enumeration ones, true or false for Boolean ones.
    events
        ``"refuse"`` (the default): an FMU with event indicators or time events is refused.
        ``"at-steps"``: an event inside a step takes effect at its end. ``"located"``: each event is found
        inside the step (a time event, or an indicator's sign change by bisection) and handled there.
    orders
        ``{output: q}`` for outputs that depend on no input (sources): how many time derivatives of theirs
        to expose (default 0: the value only).
    rtol, atol
        CVode's relative and absolute tolerances; without ``atol``, the absolute tolerance of each state is
        rtol times its nominal value (as FMPy sets it).
    """

    def __init__(self, fmu: str = "", integrator: str = "euler", substeps: int = 1,
                 start: Mapping[str, float | int | bool] | None = None, events: str = "refuse",
                 orders: Mapping[str, int] | None = None, rtol: float = 1e-6, atol: float | None = None) -> None:
        if not fmu:
            raise ValueError('fmu: give the path of a Model Exchange FMU (parameters = { fmu = "part.fmu" })')
        path = self._path = Path(fmu)
        if not path.is_file():
            raise ValueError(f"fmu: {path} does not exist (relative paths start at {Path.cwd()})")
        self._cvode = integrator == "cvode"
        if not self._cvode:
            self._integrate = integrators.get_integrator(integrator)
        if isinstance(rtol, bool) or not isinstance(rtol, int | float) or not 1e-14 <= rtol <= 0.1:
            raise ValueError(f"rtol must be a number from 1e-14 to 0.1, got {rtol!r}")
        self._rtol = float(rtol)
        if atol is not None and (isinstance(atol, bool) or not isinstance(atol, int | float) or not 0 < atol <= 1):
            raise ValueError(f"atol must be a number above 0 and at most 1 (or left out), got {atol!r}")
        self._atol = None if atol is None else float(atol)
        self._solver: Any = None
        if not (isinstance(substeps, int) and not isinstance(substeps, bool) and substeps >= 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        self._substeps = substeps
        if events not in ("refuse", "at-steps", "located"):
            raise ValueError(f'events must be "refuse", "at-steps" or "located", got {events!r}')
        self._events = events
        md, _, problems = check_fmu(path)
        if md is None or problems:
            raise ValueError(f"fmu: {path}: {problems[0]}")
        self.model = md
        if md.model_exchange is None:
            raise ValueError(f"fmu: {path.name} is a Co-Simulation FMU (no <ModelExchange> element); name it as "
                             'the source (source = "part.fmu") or use cosim_bus.fmi:CoSimulationFMU')
        if md.event_indicators and events == "refuse":
            raise ValueError(f"fmu: {path.name} has {md.event_indicators} event indicator"
                             f"{'s' if md.event_indicators > 1 else ''}: {EVENTS_HINT}")
        model_problems = md.problems("ModelExchange")
        if model_problems:
            raise ValueError(f"fmu: {model_problems[0]}")
        extra = check_orders(md, orders)
        self._outputs = md.outputs
        # Float64 (FMI 2.0: Real) variables go through the fast calls; Float32 ones as typed values
        self._chains: dict[str, Chain] = {o.name: md.chain(o, extra.get(o.name, 0)) for o in self._outputs
                                          if o.kind == "Real" and o.fmi_type != "Float32"}
        self._inputs = md.inputs
        self._cont = [v for v in self._inputs if not v.discrete and v.fmi_type != "Float32"]
        self._cont32 = [v for v in self._inputs if not v.discrete and v.fmi_type == "Float32"]
        self._disc = [v for v in self._inputs if v.discrete]
        states = md.states
        self._n = len(states)
        self._inst: Instance = open_instance(path, md, "ModelExchange")
        self._finalizer = weakref.finalize(self, self._inst.release)
        self._dd = md.directional_derivatives
        self._setup(states, start or {})

    @translated
    def _setup(self, states: list[Variable], start: Mapping[str, object]) -> None:
        inst, md = self._inst, self.model
        n = self._n
        # buffers of the calls of every step
        self._in_vrs = refs([v.vr for v in self._cont])
        self._in_vals = reals(len(self._cont))
        self._state_vrs = refs([x.vr for x in states])
        self._x, self._trial_x, self._dx = reals(n), reals(n), reals(n)
        self._one = reals(1)
        below: list[tuple[str, int, int]] = []  # (output, level, vr) of the levels read by value, below the top
        self._flows_below: list[tuple[str, int, Any, int]] = []  # (output, level, vr array, times along the flow)
        top_vrs, self._top_flows, self._top_typed = [], [], []
        self._top_names: list[str] = []
        for o in self._outputs:
            chain = self._chains.get(o.name)
            if chain is None:  # Integer, Boolean, Enumeration, Float32: order 0, read by type
                self._top_typed.append(o)
                continue
            for k, level in enumerate(chain.levels[:-1]):
                if level.how == "flow":
                    self._flows_below.append((o.name, k, refs([level.variable.vr]), level.flow))
                else:
                    below.append((o.name, k, level.variable.vr))
            top = chain.top
            if top.how == "flow":
                self._top_flows.append((o.name, refs([top.variable.vr]), top.flow))
            else:
                self._top_names.append(o.name)
                top_vrs.append(top.variable.vr)
        self._below = below
        self._d_vrs = refs([vr for _, _, vr in below])
        self._d_vals = reals(len(below))
        self._top_vrs, self._top_vals = refs(top_vrs), reals(len(top_vrs))
        self._orders = {o.name: (len(self._chains[o.name].levels) - 1 if o.name in self._chains else 0)
                        for o in self._outputs}
        self._t = 0.0
        self._poly: Inputs | None = None  # during a step with polynomial inputs: they, set at each evaluation
        by_name = {v.name: v for v in md.variables}
        chosen: list[tuple[Variable, float | int | bool]] = []
        for name, value in start.items():
            var = by_name.get(name)
            if var is None:
                raise ValueError(f"start: the FMU has no variable {name!r}")
            chosen.append((var, coerce_start(var, value)))
        for var, value in chosen:
            try:
                inst.set_values([var], [value])
            except Exception as exc:
                # a parameter the FMU refuses: a bad parameter (ValueError), not a failure of the run
                refused = inst.failure(exc, f"the start value {value!r} of {var.name!r} was refused")
                raise ValueError(str(refused)) from None
        inst.enter_initialization(0.0, md.tolerance)
        inst.exit_initialization()
        self._disc_vals = inst.get_values(self._disc)
        self._n_ev = md.event_indicators
        self._z = reals(self._n_ev)
        self._next_event: float | None = None
        self.events_handled = 0
        self._settle()  # the event iteration that ends initialization (FMI 2.0; FMI 3.0 is in event mode too)
        if self._next_event is not None and self._events == "refuse":
            raise ValueError(f"fmu: {self._path.name} schedules a time event at t = {self._next_event:g}: "
                             f"{EVENTS_HINT}")
        inst.get_states(self._x, n)

    # -- event handling ------------------------------------------------------------------------------------
    def _settle(self) -> None:
        """Iterate the FMU's discrete states (it is in event mode), then return to continuous time."""
        inst = self._inst
        for _ in range(100):
            again, terminate, changed, nxt = inst.update_discrete()
            if terminate:
                raise RuntimeError(f"{self._path.name} asked to terminate the simulation at t = {self._t:g}"
                                   + self._said())
            if not again:
                break
        else:
            raise RuntimeError(f"{self._path.name} did not settle its discrete states in 100 iterations at "
                               f"t = {self._t:g}" + self._said())
        inst.enter_continuous()
        if changed:
            inst.get_states(self._x, self._n)
        self._next_event = nxt
        if self._n_ev:
            inst.get_indicators(self._z, self._n_ev)

    def _said(self) -> str:
        lines = self._inst.log.take()
        return f"; the FMU logged: {' | '.join(lines)}" if lines else ""

    def _event(self) -> None:
        """An event at the current time: event mode, the event iteration, continuous time again."""
        self._inst.enter_event_mode()
        self._settle()
        self.events_handled += 1

    # -- evaluations -----------------------------------------------------------------------------------------
    def _set_inputs(self, u: Mapping[str, float]) -> None:
        if self._cont:
            vals = self._in_vals
            for i, v in enumerate(self._cont):
                vals[i] = u[v.name]
            self._inst.set_reals(self._in_vrs, len(self._cont), vals)
        if self._cont32:
            self._inst.set_values(self._cont32, [u[v.name] for v in self._cont32])

    def _set_discrete(self, u: Mapping[str, float]) -> None:
        """Discrete inputs that changed, set in event mode at the current time (then the event iteration)."""
        new = [_typed(v, u[v.name]) for v in self._disc]
        if new != self._disc_vals:
            self._inst.enter_event_mode()
            self._inst.set_values(self._disc, new)
            self._disc_vals = new
            self._settle()

    def _set_trial(self, t: float, x: np.ndarray) -> None:
        """Time and states (and polynomial inputs) for an evaluation that is not (yet) the FMU's state."""
        if self._poly is not None:
            self._set_inputs(self._poly.at(t))
        self._inst.set_time(t)
        self._trial_x[:] = x.tolist()
        self._inst.set_states(self._trial_x, self._n)

    def _rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        self._set_trial(t, x)
        self._inst.get_derivatives(self._dx, self._n)
        return np.array(self._dx[:], dtype=float)

    def _along(self, vr: Any, m: int, x: np.ndarray) -> float:
        """The m-th time derivative along the flow (inputs as set) of variable ``vr`` at states ``x``."""
        inst, n = self._inst, self._n
        self._trial_x[:] = x.tolist()
        inst.set_states(self._trial_x, n)
        if m == 0:
            inst.get_reals(vr, 1, self._one)
            return float(self._one[0])
        inst.get_derivatives(self._dx, n)
        f = np.array(self._dx[:], dtype=float)
        if m == 1 and self._dd:
            inst.directional(vr, 1, self._state_vrs, n, reals(n, f.tolist()), self._one)
            return float(self._one[0])
        scale = float(np.max(np.abs(f))) if n else 0.0
        if scale == 0.0:
            return 0.0
        h: float = _EPS ** (1.0 / (m + 2)) * (1.0 + float(np.max(np.abs(x)))) / scale
        return (self._along(vr, m - 1, x + h * f) - self._along(vr, m - 1, x - h * f)) / (2.0 * h)

    def _flow(self, vr: Any, m: int) -> float:
        x = np.array(self._x[:], dtype=float)
        try:
            return self._along(vr, m, x)
        finally:
            self._inst.set_states(self._x, self._n)

    # -- the subsystem contract ------------------------------------------------------------------------
    def describe(self) -> Description:
        units = {v.name: v.unit for v in self._outputs}
        return Description(inputs=[Input(v.name, v.unit) for v in self._inputs],
                           outputs=[Output(o.name, self._orders[o.name], units[o.name]) for o in self._outputs],
                           input_order=MAX_INPUT_ORDER if self._cont or self._cont32 else 0)

    @translated
    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        if self._disc:
            self._set_discrete(u)
        self._set_inputs(u)  # held inputs: once for the step (a plain mapping is held too)
        self._poly = u if isinstance(u, Inputs) and u.order > 0 and (self._cont or self._cont32) else None
        try:
            self._step(t, dt)
        finally:
            self._poly = None

    def _step(self, t: float, dt: float) -> None:
        t0, x0, span = t, np.array(self._x[:], dtype=float), dt  # what is left of the step
        for _ in range(MAX_EVENTS_PER_STEP):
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
            raise RuntimeError(f"more than {MAX_EVENTS_PER_STEP} events in the step from t = {t:g}: the FMU's "
                               "modes chatter; try events = \"at-steps\" or a smaller dt")
        event = self._commit(t + dt, x1)
        if self._events == "refuse":
            if event:
                raise RuntimeError(f"the FMU asked for event handling at t = {self._t:g}: {EVENTS_HINT}")
            return
        crossed = False
        if self._n_ev:
            before = self._z[:]
            self._inst.get_indicators(self._z, self._n_ev)
            crossed = _crossed(before, self._z[:])
        passed = self._next_event is not None and self._t >= self._next_event
        if event or crossed or passed:
            self._event()

    def _advance(self, t0: float, x0: np.ndarray, h: float, dt: float) -> np.ndarray:
        """The states at t0 + h from x0 at t0 (the integrator's steps as for a whole macro step, in proportion)."""
        if self._n == 0:
            return x0
        if self._cvode:
            return self._cvode_advance(t0, x0, h)
        n = max(1, math.ceil(self._substeps * h / dt - 1e-9))
        return integrators.substeps(self._integrate, self._rhs, t0, x0, h, n)

    def _cvode_time(self, t: float) -> None:
        if self._poly is not None:
            self._set_inputs(self._poly.at(t))
        self._inst.set_time(t)

    def _cvode_advance(self, t0: float, x0: np.ndarray, h: float) -> np.ndarray:
        """The states at t0 + h from x0 at t0, by CVode (restarted at t0: the states may have been restored)."""
        from fmpy.sundials import CVodeSolver

        self._set_trial(t0, x0)
        if self._solver is None:
            inst = self._inst
            self._solver = CVodeSolver(nx=self._n, nz=0, get_x=inst.get_states, set_x=inst.set_states,
                                       get_dx=inst.get_derivatives, get_z=lambda z, nz: None,
                                       get_nominals=inst.get_nominals, set_time=self._cvode_time, input=None,
                                       startTime=t0, relativeTolerance=self._rtol, maxNumSteps=100000)
        self._solver.reset(t0)
        if self._atol is not None:  # reset set rtol times the nominals; the tolerance the parameters ask for
            from fmpy.sundials.cvode import CVodeSVtolerances

            self._solver.npabstol[:] = self._atol
            CVodeSVtolerances(self._solver.cvode_mem, self._rtol, self._solver.abstol)
        try:
            self._solver.step(t0, t0 + h)
        except RuntimeError as exc:
            raise RuntimeError(f"{self._path.name}: CVode failed from t = {t0:g} over {h:g} s: {exc}") from None
        out = reals(self._n)
        self._inst.get_states(out, self._n)
        return np.array(out[:], dtype=float)

    def _commit(self, t: float, x: np.ndarray) -> bool:
        """Make (t, x) the FMU's state and end the integrator step; whether the FMU asks for an event."""
        if self._poly is not None:
            self._set_inputs(self._poly.at(t))  # the inputs at t, for the event handling there
        self._t = t
        self._inst.set_time(t)
        self._x = reals(self._n, x.tolist())
        self._inst.set_states(self._x, self._n)
        event, terminate = self._inst.completed_step()
        if terminate:
            raise RuntimeError(f"the FMU asked to terminate the simulation at t = {t:g}" + self._said())
        return event

    def _indicators_at(self, t: float, x: np.ndarray) -> list[float]:
        self._set_trial(t, x)
        z = reals(self._n_ev)
        self._inst.get_indicators(z, self._n_ev)
        values: list[float] = z[:]  # a ctypes array of c_double sliced: a list of float
        return values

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

    @translated
    def derivatives(self) -> dict[str, list[float]]:
        out: dict[str, list[float]] = {o.name: [0.0] * self._orders[o.name] for o in self._outputs}
        if self._below:
            self._inst.get_reals(self._d_vrs, len(self._below), self._d_vals)
            for (name, k, _), value in zip(self._below, self._d_vals[:]):
                out[name][k] = value
        for name, k, vr, m in self._flows_below:
            out[name][k] = self._flow(vr, m)
        return out

    @translated
    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        self._set_inputs(u)  # the states are untouched; the next step sets its own inputs
        out: dict[str, float] = {}
        if self._top_names:
            self._inst.get_reals(self._top_vrs, len(self._top_names), self._top_vals)
            out.update(zip(self._top_names, self._top_vals[:]))
        for name, vr, m in self._top_flows:
            out[name] = self._flow(vr, m)
        if self._top_typed:
            out.update(zip((o.name for o in self._top_typed), self._inst.get_values(self._top_typed)))
        return out

    @translated
    def _directional_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        """d y^(q) / d u at the trial inputs, from the FMU's directional derivatives (one input at a time)."""
        self._set_inputs(u)
        n_out = len(self._top_names)
        seed, column = reals(1, [1.0]), reals(n_out)
        out: dict[str, dict[str, float]] = {o.name: {} for o in self._outputs}
        for v in self._inputs:
            if v.discrete or v.fmi_type == "Float32":
                for o in self._outputs:
                    out[o.name][v.name] = 0.0  # held over the step: y^(q) at trial values does not move with it
                continue
            self._inst.directional(self._top_vrs, n_out, refs([v.vr]), 1, seed, column)
            for name, value in zip(self._top_names, column[:]):
                out[name][v.name] = value
        return out

    def save_state(self) -> bytes:
        """Time, states, event indicators (the reference for the next sign change), the next time event (NaN:
        none), the count of events handled and the discrete inputs as last set."""
        nxt = math.nan if self._next_event is None else self._next_event
        return np.array([self._t, *self._x[:], *self._z[:], nxt, self.events_handled, *self._disc_vals],
                        dtype=float).tobytes()

    @translated
    def restore_state(self, data: bytes) -> None:
        saved = np.frombuffer(data, dtype=float)
        n, size = self._n, self._n + self._n_ev + 3
        if saved.size not in (size + len(self._disc), size, n + 1):  # n + 1: time and states only, as before
            raise ValueError(f"a saved state of this FMU holds {size + len(self._disc)} numbers, got {saved.size}")
        self._t = float(saved[0])
        self._x = reals(n, saved[1:n + 1].tolist())
        if saved.size == size + len(self._disc) and self._disc:
            disc = [_typed(v, x) for v, x in zip(self._disc, saved[size:].tolist())]
            if disc != self._disc_vals:
                self._inst.enter_event_mode()
                self._inst.set_values(self._disc, disc)
                self._disc_vals = disc
                self._settle()
        self._inst.set_time(self._t)
        self._inst.set_states(self._x, n)
        if self._events != "refuse":  # modes follow from the restored states (discrete states are not saved)
            self._event()
        if saved.size >= size:  # as they were, not as this event iteration (at other inputs) makes them
            self._z[:] = saved[n + 1:n + 1 + self._n_ev].tolist()
            nxt = float(saved[size - 2])
            self._next_event = None if math.isnan(nxt) else nxt
            self.events_handled = int(saved[size - 1])


def _typed(var: Variable, value: float) -> float:
    """A discrete input's value as the FMU takes it (Integer and Enumeration rounded, Boolean: nonzero)."""
    if var.kind == "Boolean":
        return float(value != 0.0)
    if var.kind in ("Integer", "Enumeration"):
        return float(round(value))
    return float(value)


def _crossed(before: list[float], after: list[float]) -> bool:
    """Whether an event indicator changed sign."""
    return any((a > 0) != (b > 0) for a, b in zip(before, after))

"""A Co-Simulation FMU (FMI 2.0 or 3.0) as a subsystem: the FMU integrates itself, cosim-bus steps it.

What the standard gives the coordinator, and so what such an FMU can do here:

* outputs of order 0: ``top(u)`` sets the trial inputs and reads the outputs at the communication point.
  Every output can take part so in ordinary links and be recorded;
* an output of relative order q >= 1 (from the model structure) exposes y .. y^(q) when the FMU gives its
  output derivatives up to order q (``maxOutputDerivativeOrder``), else, when it can get and set its state,
  by short probing steps from the saved state with the trial inputs held (y^(q) of the polynomial through
  q + 4 probed values, each probe 5 % of the macro step by default: x'' of the example oscillator to 1e-8,
  smooth in the inputs to about 1e-11, as window series need). Without either, the output has order 0, and
  ``cosim fmu`` says which capability is missing;
* inputs are set before each ``fmiXDoStep`` and held over the step; with ``canInterpolateInputs`` (FMI 2.0)
  their first derivative is set too (input order 1);
* ``save_state`` / ``restore_state`` need ``canGetAndSetFMUstate`` and ``canSerializeFMUstate``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..subsystem import Description, Input, Inputs, Output, Subsystem
from .archive import check_fmu, open_instance
from .instance import Instance, reals, refs
from .model import ModelDescription, Variable
from .model_exchange import coerce_start, translated

__all__ = ["CoSimulationFMU", "bound_class", "output_orders", "MAX_PROBE_ORDER"]

#: The highest relative order had by probing steps (the polynomial's degree is this + 1).
MAX_PROBE_ORDER = 2


def output_orders(md: ModelDescription) -> dict[str, tuple[int, str]]:
    """``{output: (order, how)}`` of a Co-Simulation FMU: how is "value", "output derivatives", "probing",
    or why a higher structural order is not available."""
    cs = md.co_simulation
    if cs is None:
        raise ValueError(f"{md.model_name or 'the FMU'} has no <CoSimulation> element; use cosim_bus.fmi:FMU for "
                         "Model Exchange")
    out: dict[str, tuple[int, str]] = {}
    for y in md.outputs:
        q = 0
        if y.kind == "Real" and md.derivatives:
            try:
                q = md.chain(y).order or 0
            except ValueError:
                q = 0
        if q == 0:
            out[y.name] = (0, "value")
        elif cs.max_output_derivative_order >= q:
            out[y.name] = (q, "output derivatives")
        elif cs.get_set_state and q <= MAX_PROBE_ORDER:
            out[y.name] = (q, "probing")
        else:
            out[y.name] = (0, f"relative order {q} by the model structure, but the FMU gives output derivatives "
                              f"only up to order {cs.max_output_derivative_order} and "
                              + ("cannot get and set its state" if not cs.get_set_state else
                                 f"probing reaches order {MAX_PROBE_ORDER}") + ": order 0 (ordinary links only)")
    return out


class CoSimulationFMU(Subsystem):
    """A Co-Simulation FMU (FMI 2.0 or 3.0) as a subsystem (see the module docstring).

    Parameters
    ----------
    fmu
        Path of the ``.fmu`` file.
    start
        Start values to set before initialization, by variable name.
    probe
        Length of each probing step, as a fraction of the macro step (orders had by probing): long enough
        that the FMU's rounding does not show in y^(q) (it would in the coordinator's differences and
        window series), short enough for the polynomial through the probed values to hold.
    """

    def __init__(self, fmu: str = "", start: Mapping[str, float | int | bool] | None = None,
                 probe: float = 0.05) -> None:
        if not fmu:
            raise ValueError('fmu: give the path of a Co-Simulation FMU (parameters = { fmu = "part.fmu" })')
        path = self._path = Path(fmu)
        if not path.is_file():
            raise ValueError(f"fmu: {path} does not exist (relative paths start at {Path.cwd()})")
        if isinstance(probe, bool) or not isinstance(probe, int | float) or not 1e-8 <= probe <= 0.1:
            raise ValueError(f"probe must be a number from 1e-8 to 0.1 (a fraction of the step), got {probe!r}")
        self._probe = float(probe)
        md, _, problems = check_fmu(path)
        if md is None or problems:
            raise ValueError(f"fmu: {path}: {problems[0]}")
        if md.co_simulation is None:
            raise ValueError(f"fmu: {path.name} has no <CoSimulation> element; use cosim_bus.fmi:FMU for Model "
                             "Exchange")
        self.model = md
        self._inputs = md.inputs
        self._outputs = md.outputs
        self._orders = output_orders(md)
        self._inst: Instance = open_instance(path, md, "CoSimulation")
        self._finalizer = weakref.finalize(self, self._inst.release)
        self._interpolate = md.co_simulation.input_derivatives and md.major == 2
        self._setup(start or {})

    @translated
    def _setup(self, start: Mapping[str, object]) -> None:
        inst, md = self._inst, self.model
        by_name = {v.name: v for v in md.variables}
        for name, value in start.items():
            var = by_name.get(name)
            if var is None:
                raise ValueError(f"start: the FMU has no variable {name!r}")
            try:
                inst.set_values([var], [coerce_start(var, value)])
            except (RuntimeError, ValueError):
                raise
            except Exception as exc:
                # a parameter the FMU refuses: a bad parameter (ValueError), not a failure of the run
                refused = inst.failure(exc, f"the start value {value!r} of {var.name!r} was refused")
                raise ValueError(str(refused)) from None
        inst.enter_initialization(0.0, md.tolerance)
        inst.exit_initialization()  # FMI 3.0 without event mode: in step mode now
        fast = ("Real", "Float64")  # through the Float64 calls; the others as typed values
        self._real_in = [v for v in self._inputs if v.fmi_type in fast]
        self._typed_in = [v for v in self._inputs if v.fmi_type not in fast]
        self._in_vrs, self._in_vals = refs([v.vr for v in self._real_in]), reals(len(self._real_in))
        self._real_out = [o for o in self._outputs if o.fmi_type in fast]
        self._typed_out = [o for o in self._outputs if o.fmi_type not in fast]
        self._out_vrs, self._out_vals = refs([o.vr for o in self._real_out]), reals(len(self._real_out))
        self._t = 0.0
        self._dt = 0.0  # the last macro step (the probes' scale)

    # -- helpers -------------------------------------------------------------------------------------------
    def _set_inputs(self, u: Mapping[str, float]) -> None:
        if self._real_in:
            for i, v in enumerate(self._real_in):
                self._in_vals[i] = u[v.name]
            self._inst.set_reals(self._in_vrs, len(self._real_in), self._in_vals)
        if self._typed_in:
            self._inst.set_values(self._typed_in, [u[v.name] for v in self._typed_in])

    def _values(self) -> dict[str, float]:
        out: dict[str, float] = {}
        if self._real_out:
            self._inst.get_reals(self._out_vrs, len(self._real_out), self._out_vals)
            out.update(zip((o.name for o in self._real_out), self._out_vals[:]))
        if self._typed_out:
            out.update(zip((o.name for o in self._typed_out), self._inst.get_values(self._typed_out)))
        return out

    def _output_derivative(self, var: Variable, k: int) -> float:
        value = reals(1)
        self._inst.output_derivatives(refs([var.vr]), 1, k, value)
        return float(value[0])

    def _probed(self, names: list[str], upto: int) -> dict[str, list[float]]:
        """y, y', .., y^(upto) of ``names`` at the current time with the inputs as set, from probing steps of
        the saved state (a polynomial of degree upto + 1 through the probed values), the state restored."""
        scale = self._dt if self._dt > 0 else 1.0
        h = self._probe * scale
        degree = upto + 3  # a polynomial through upto + 4 probed values: the error of y^(upto) goes as h^4
        state = self._inst.get_state()
        try:
            samples = [self._values()]
            t = self._t
            for _ in range(degree):
                self._inst.do_step(t, h)
                t += h
                samples.append(self._values())
            self._inst.set_state(state)
        finally:
            self._inst.free_state(state)
        steps = np.arange(degree + 1, dtype=float)  # in units of h: a well-conditioned interpolation
        out = {}
        for name in names:
            ys = np.array([s[name] for s in samples])
            coefficients = np.polynomial.polynomial.polyfit(steps, ys, degree)
            out[name] = [float(coefficients[k] * math.factorial(k) / h**k) for k in range(upto + 1)]
        return out

    # -- the subsystem contract ------------------------------------------------------------------------
    def describe(self) -> Description:
        return Description(inputs=[Input(v.name, v.unit) for v in self._inputs],
                           outputs=[Output(o.name, self._orders[o.name][0], o.unit) for o in self._outputs],
                           input_order=1 if self._interpolate and self._real_in else 0)

    @translated
    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        self._set_inputs(u)
        if self._interpolate and isinstance(u, Inputs) and u.order >= 1 and self._real_in:
            rates = reals(len(self._real_in), [u.derivative(v.name, 1) for v in self._real_in])
            self._inst.set_input_derivatives(self._in_vrs, len(self._real_in), 1, rates)
        if self._inst.do_step(t, dt):
            raise RuntimeError(f"{self._path.name} asked to terminate the simulation at t = {t + dt:g}")
        self._t, self._dt = t + dt, dt

    @translated
    def derivatives(self) -> dict[str, list[float]]:
        values = self._values()
        out: dict[str, list[float]] = {}
        probe = [o.name for o in self._outputs if self._orders[o.name][1] == "probing"]
        probed = self._probed(probe, max(self._orders[n][0] for n in probe) - 1) if probe else {}
        for o in self._outputs:
            q, how = self._orders[o.name]
            if how == "output derivatives":
                out[o.name] = [values[o.name]] + [self._output_derivative(o, k) for k in range(1, q)]
            elif how == "probing":
                out[o.name] = [values[o.name]] + probed[o.name][1:q]
            else:
                out[o.name] = []
        return out

    @translated
    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        self._set_inputs(u)
        values = self._values()
        probe = [o.name for o in self._outputs if self._orders[o.name][1] == "probing"]
        probed = self._probed(probe, max(self._orders[n][0] for n in probe)) if probe else {}
        out = {}
        for o in self._outputs:
            q, how = self._orders[o.name]
            out[o.name] = (self._output_derivative(o, q) if how == "output derivatives" else
                           probed[o.name][q] if how == "probing" else values[o.name])
        return out

    @translated
    def _save(self) -> bytes:
        fmu = self._inst.fmu  # type: ignore[attr-defined]
        state = self._inst.get_state()
        try:
            data = fmu.serializeFMUstate(state) if self.model.major == 2 else fmu.serializeFMUState(state)
        finally:
            self._inst.free_state(state)
        return np.array([self._t, self._dt]).tobytes() + bytes(data)

    @translated
    def _restore(self, data: bytes) -> None:
        if len(data) < 16:
            raise ValueError("a saved state of this FMU holds its time and its serialized state; got too few bytes")
        self._t, self._dt = (float(v) for v in np.frombuffer(data[:16], dtype=float))
        fmu = self._inst.fmu  # type: ignore[attr-defined]
        state = fmu.deSerializeFMUstate(data[16:]) if self.model.major == 2 else fmu.deserializeFMUState(data[16:])
        try:
            self._inst.set_state(state)
        finally:
            self._inst.free_state(state)


def bound_class(path: Path, md: ModelDescription) -> type[Subsystem]:
    """:class:`CoSimulationFMU` with ``fmu`` fixed to ``path`` (of model description ``md``), offering
    checkpoints when the FMU can serialize its state."""
    assert md.co_simulation is not None

    checkpoints = md.co_simulation.get_set_state and md.co_simulation.serialize

    class BoundCoSimulationFMU(CoSimulationFMU):
        def __init__(self, start: Mapping[str, float | int | bool] | None = None, probe: float = 0.05) -> None:
            super().__init__(fmu=str(path), start=start, probe=probe)

        if checkpoints:
            save_state = CoSimulationFMU._save
            restore_state = CoSimulationFMU._restore

    return BoundCoSimulationFMU


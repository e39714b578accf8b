"""FMI 3.0 instances on FMPy's ``FMU3Model`` and ``FMU3Slave`` (the :class:`~cosim_bus.fmi.instance.Instance`
calls as FMI 3.0 names them)."""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from .instance import Instance, LogBook, RealArray, RefArray, refs
from .model import ModelDescription, Variable

__all__ = ["Model3", "Slave3"]

_CTYPES: dict[str, type[ctypes._SimpleCData[Any]]] = {
    "Float64": ctypes.c_double, "Float32": ctypes.c_float, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8,
    "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Boolean": ctypes.c_bool,
    "Enumeration": ctypes.c_int64}


class _Common3(Instance):
    version = 3
    kind = "ModelExchange"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        from fmpy.fmi3 import FMU3Model, FMU3Slave

        self.fmu = self._load(FMU3Model if self.kind == "ModelExchange" else FMU3Slave)

        def log_message(env: object, status: int, category: bytes | None, message: bytes | None) -> None:
            log.line(status, category, message)

        which = "fmi3InstantiateModelExchange" if self.kind == "ModelExchange" else "fmi3InstantiateCoSimulation"
        self._instantiate(lambda: self.fmu.instantiate(loggingOn=False, logMessage=log_message), which)
        c, f = self.fmu.component, self.fmu
        self.c = c
        set64, get64 = f.fmi3SetFloat64, f.fmi3GetFloat64
        self.set_reals = lambda vrs, n, values: set64(c, vrs, n, values, n)
        self.get_reals = lambda vrs, n, values: get64(c, vrs, n, values, n)
        dd = f.fmi3GetDirectionalDerivative
        self.directional = lambda unknowns, nu, knowns, nk, seed, out: dd(c, unknowns, nu, knowns, nk, seed, nk,
                                                                           out, nu)

    def _typed(self, var: Variable, verb: str) -> tuple[Callable[..., Any], type[ctypes._SimpleCData[Any]]]:
        name = "Int64" if var.fmi_type == "Enumeration" else var.fmi_type
        return getattr(self.fmu, f"fmi3{verb}{name}"), _CTYPES[var.fmi_type]

    def set_values(self, variables: Sequence[Variable], values: Sequence[float | int | bool]) -> None:
        for var, value in zip(variables, values):
            fn, ctype = self._typed(var, "Set")
            cast: Callable[[float | int | bool], float | int | bool] = (
                float if var.kind == "Real" else bool if var.kind == "Boolean" else int)
            fn(self.c, refs([var.vr]), 1, (ctype * 1)(cast(value)), 1)

    def get_values(self, variables: Sequence[Variable]) -> list[float]:
        out = []
        for var in variables:
            fn, ctype = self._typed(var, "Get")
            value = (ctype * 1)()
            fn(self.c, refs([var.vr]), 1, value, 1)
            out.append(float(value[0]))
        return out

    def enter_initialization(self, start_time: float, tolerance: float | None) -> None:
        self.fmu.fmi3EnterInitializationMode(self.c, tolerance is not None, tolerance or 0.0, start_time, False, 0.0)

    def exit_initialization(self) -> None:
        self.fmu.fmi3ExitInitializationMode(self.c)

    def enter_event_mode(self) -> None:
        self.fmu.fmi3EnterEventMode(self.c)

    def update_discrete(self) -> tuple[bool, bool, bool, float | None]:
        again, terminate, nominals, changed, defined = (ctypes.c_bool(False) for _ in range(5))
        when = ctypes.c_double(0.0)
        self.fmu.fmi3UpdateDiscreteStates(self.c, ctypes.byref(again), ctypes.byref(terminate),
                                          ctypes.byref(nominals), ctypes.byref(changed), ctypes.byref(defined),
                                          ctypes.byref(when))
        return again.value, terminate.value, changed.value, when.value if defined.value else None

    def get_state(self) -> object:
        state = ctypes.c_void_p()
        self.fmu.fmi3GetFMUState(self.c, ctypes.byref(state))
        return state

    def set_state(self, state: object) -> None:
        self.fmu.fmi3SetFMUState(self.c, state)

    def free_state(self, state: object) -> None:
        self.fmu.fmi3FreeFMUState(self.c, ctypes.byref(state))  # type: ignore[arg-type]

    def _terminate(self) -> None:
        self.fmu.fmi3Terminate(self.c)

    def _free(self) -> None:
        self.fmu.fmi3FreeInstance(self.c)
        self.fmu.freeLibrary()


class Model3(_Common3):
    """An FMI 3.0 Model Exchange instance."""

    kind = "ModelExchange"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        c, f = self.c, self.fmu
        self.set_time = partial(f.fmi3SetTime, c)
        self.set_states = partial(f.fmi3SetContinuousStates, c)
        self.get_states = partial(f.fmi3GetContinuousStates, c)
        self.get_derivatives = partial(f.fmi3GetContinuousStateDerivatives, c)
        self.get_indicators = partial(f.fmi3GetEventIndicators, c)
        self.get_nominals = partial(f.fmi3GetNominalsOfContinuousStates, c)
        self._completed = partial(f.fmi3CompletedIntegratorStep, c, True)

    def enter_continuous(self) -> None:
        self.fmu.fmi3EnterContinuousTimeMode(self.c)

    def completed_step(self) -> tuple[bool, bool]:
        event, terminate = ctypes.c_bool(False), ctypes.c_bool(False)
        self._completed(ctypes.byref(event), ctypes.byref(terminate))
        return event.value, terminate.value


class Slave3(_Common3):
    """An FMI 3.0 Co-Simulation instance."""

    kind = "CoSimulation"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        self._do_step = partial(self.fmu.fmi3DoStep, self.c)
        cs = md.co_simulation
        self._final = not (cs is not None and cs.get_set_state)  # noSetFMUStatePriorToCurrentPoint

    def do_step(self, t: float, h: float) -> bool:
        event, terminate, early = ctypes.c_bool(False), ctypes.c_bool(False), ctypes.c_bool(False)
        last = ctypes.c_double(0.0)
        self._do_step(t, h, self._final, ctypes.byref(event), ctypes.byref(terminate), ctypes.byref(early),
                      ctypes.byref(last))
        return terminate.value

    def output_derivatives(self, vrs: RefArray, n: int, order: int, out: RealArray) -> None:
        self.fmu.fmi3GetOutputDerivatives(self.c, vrs, n, (ctypes.c_int32 * n)(*([order] * n)), out, n)

"""FMI 2.0 instances on FMPy's ``FMU2Model`` and ``FMU2Slave`` (the :class:`~cosim_bus.fmi.instance.Instance`
calls as FMI 2.0 names them)."""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from functools import partial
from pathlib import Path

from .instance import Instance, LogBook, RealArray, RefArray, refs
from .model import ModelDescription, Variable

__all__ = ["Model2", "Slave2"]


def _callbacks(log: LogBook) -> object:
    """fmi2CallbackFunctions whose logger formats the FMU's message (FMPy's native proxy does the printf) and
    hands it to ``log``."""
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
    )
    from fmpy.logging import addLoggerProxy

    def logger(env: object, instance: bytes | None, status: int, category: bytes | None,
               message: bytes | None) -> None:
        log.line(status, category, message)

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    return callbacks


class _Common2(Instance):
    version = 2
    kind = "ModelExchange"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        self.fmu = self._load(FMU2Model if self.kind == "ModelExchange" else FMU2Slave)
        self._callbacks = _callbacks(log)
        self._instantiate(lambda: self.fmu.instantiate(callbacks=self._callbacks, loggingOn=False), "fmi2Instantiate")
        c, f = self.fmu.component, self.fmu
        self.c = c
        self.set_reals = partial(f.fmi2SetReal, c)
        self.get_reals = partial(f.fmi2GetReal, c)
        self.directional = partial(f.fmi2GetDirectionalDerivative, c)

    def set_values(self, variables: Sequence[Variable], values: Sequence[float | int | bool]) -> None:
        for var, value in zip(variables, values):
            vr = refs([var.vr])
            if var.kind == "Real":
                self.fmu.fmi2SetReal(self.c, vr, 1, (ctypes.c_double * 1)(float(value)))
            elif var.kind == "Boolean":
                self.fmu.fmi2SetBoolean(self.c, vr, 1, (ctypes.c_int * 1)(int(bool(value))))
            else:
                self.fmu.fmi2SetInteger(self.c, vr, 1, (ctypes.c_int * 1)(int(value)))

    def get_values(self, variables: Sequence[Variable]) -> list[float]:
        out = []
        for var in variables:
            vr = refs([var.vr])
            if var.kind == "Real":
                value = (ctypes.c_double * 1)()
                self.fmu.fmi2GetReal(self.c, vr, 1, value)
            elif var.kind == "Boolean":
                value = (ctypes.c_int * 1)()  # type: ignore[assignment]
                self.fmu.fmi2GetBoolean(self.c, vr, 1, value)
            else:
                value = (ctypes.c_int * 1)()  # type: ignore[assignment]
                self.fmu.fmi2GetInteger(self.c, vr, 1, value)
            out.append(float(value[0]))
        return out

    def enter_initialization(self, start_time: float, tolerance: float | None) -> None:
        self.fmu.fmi2SetupExperiment(self.c, int(tolerance is not None), tolerance or 0.0, start_time, 0, 0.0)
        self.fmu.fmi2EnterInitializationMode(self.c)

    def exit_initialization(self) -> None:
        self.fmu.fmi2ExitInitializationMode(self.c)

    def get_state(self) -> object:
        state = ctypes.c_void_p()
        self.fmu.fmi2GetFMUstate(self.c, ctypes.byref(state))
        return state

    def set_state(self, state: object) -> None:
        self.fmu.fmi2SetFMUstate(self.c, state)

    def free_state(self, state: object) -> None:
        self.fmu.fmi2FreeFMUstate(self.c, ctypes.byref(state))  # type: ignore[arg-type]

    def _terminate(self) -> None:
        self.fmu.fmi2Terminate(self.c)

    def _free(self) -> None:
        self.fmu.fmi2FreeInstance(self.c)
        self.fmu.freeLibrary()


class Model2(_Common2):
    """An FMI 2.0 Model Exchange instance."""

    kind = "ModelExchange"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        c, f = self.c, self.fmu
        self.set_time = partial(f.fmi2SetTime, c)
        self.set_states = partial(f.fmi2SetContinuousStates, c)
        self.get_states = partial(f.fmi2GetContinuousStates, c)
        self.get_derivatives = partial(f.fmi2GetDerivatives, c)
        self.get_indicators = partial(f.fmi2GetEventIndicators, c)
        self.get_nominals = partial(f.fmi2GetNominalsOfContinuousStates, c)
        self._completed = partial(f.fmi2CompletedIntegratorStep, c, 1)

    def enter_event_mode(self) -> None:
        self.fmu.fmi2EnterEventMode(self.c)

    def update_discrete(self) -> tuple[bool, bool, bool, float | None]:
        from fmpy.fmi2 import fmi2EventInfo

        info = fmi2EventInfo()  # fresh and zeroed for every call: an FMU need not write every field
        self.fmu.fmi2NewDiscreteStates(self.c, ctypes.byref(info))
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                bool(info.valuesOfContinuousStatesChanged),
                float(info.nextEventTime) if info.nextEventTimeDefined else None)

    def enter_continuous(self) -> None:
        self.fmu.fmi2EnterContinuousTimeMode(self.c)

    def completed_step(self) -> tuple[bool, bool]:
        event, terminate = ctypes.c_int(0), ctypes.c_int(0)
        self._completed(ctypes.byref(event), ctypes.byref(terminate))
        return bool(event.value), bool(terminate.value)


class Slave2(_Common2):
    """An FMI 2.0 Co-Simulation instance."""

    kind = "CoSimulation"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        super().__init__(path, md, directory, log)
        self._do_step = partial(self.fmu.fmi2DoStep, self.c)
        cs = md.co_simulation
        self._final = 0 if cs is not None and cs.get_set_state else 1  # noSetFMUStatePriorToCurrentPoint

    def do_step(self, t: float, h: float) -> bool:
        self._do_step(t, h, self._final)
        return False

    def output_derivatives(self, vrs: RefArray, n: int, order: int, out: RealArray) -> None:
        self.fmu.fmi2GetRealOutputDerivatives(self.c, vrs, n, (ctypes.c_int * n)(*([order] * n)), out)

    def set_input_derivatives(self, vrs: RefArray, n: int, order: int, values: RealArray) -> None:
        self.fmu.fmi2SetRealInputDerivatives(self.c, vrs, n, (ctypes.c_int * n)(*([order] * n)), values)

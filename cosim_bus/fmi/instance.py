"""The version seam: one running FMU instance, whatever its FMI version, as the subsystem classes call it.

:class:`Instance` names the calls; :mod:`cosim_bus.fmi.fmi2` and :mod:`cosim_bus.fmi.fmi3` implement them on
FMPy's wrappers of the FMU's library. Values travel in ctypes arrays made once (:func:`reals`, :func:`refs`),
so a call on the hot path is the FMU's function and nothing else. A call that fails raises FMPy's
``FMICallException``; :meth:`Instance.failure` turns it into a message naming the FMU, the call and the
FMU's own log lines (its logger callback), which reach the service's output as they come.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import sys
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .model import ModelDescription, Variable

__all__ = ["Instance", "LogBook", "reals", "refs", "STATUS", "load_failure"]

STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

RealArray = Any  # ctypes.c_double * n
RefArray = Any  # ctypes.c_uint * n


def reals(n: int, values: Sequence[float] = ()) -> RealArray:
    """A ctypes array of ``n`` doubles (fmi2Real, fmi3Float64)."""
    return (ctypes.c_double * n)(*values)


def refs(vrs: Sequence[int]) -> RefArray:
    """A ctypes array of value references (fmi2ValueReference, fmi3ValueReference: unsigned int)."""
    return (ctypes.c_uint * len(vrs))(*vrs)


class LogBook:
    """The FMU's log lines: each goes to the service's output at once; the last warnings and errors are kept
    for the message of a call that fails."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._kept: deque[str] = deque(maxlen=8)

    def line(self, status: int, category: bytes | None, message: bytes | None) -> None:
        text = (message or b"").decode(errors="replace").strip()
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        cat = (category or b"").decode(errors="replace")
        print(f"FMU {self.name} [{label}{'/' + cat if cat else ''}] {text}", file=sys.stderr, flush=True)
        if status >= 1 and text:
            self._kept.append(text)

    def take(self) -> list[str]:
        """The warnings and errors logged since the last take (oldest first)."""
        lines = list(self._kept)
        self._kept.clear()
        return lines


def load_failure(path: Path, exc: BaseException) -> ValueError:
    """A ValueError for an FMU whose library could not be loaded or instantiated."""
    text = str(exc).strip()
    if isinstance(exc, AttributeError):
        name = text.split(":")[-1].strip().split()[-1] if text else "a required function"
        return ValueError(f"cannot load the FMU's library of {path.name}: it does not export {name} ({text})")
    return ValueError(f"cannot load the FMU's library of {path.name}: {text}")


class Instance:
    """One instance of an FMU (Model Exchange or Co-Simulation), by the calls cosim_bus.fmi makes.

    The hot-path calls are plain attributes bound to the FMU's functions: ``set_reals(vrs, n, values)``,
    ``get_reals(vrs, n, values)``, ``set_time(t)``, ``set_states(x, n)``, ``get_states(x, n)``,
    ``get_derivatives(dx, n)``, ``get_indicators(z, n)``, ``get_nominals(x, n)`` and
    ``directional(unknowns, n_u, knowns, n_k, seed, out)``.
    """

    version: int = 0
    set_reals: Callable[[RefArray, int, RealArray], Any]
    get_reals: Callable[[RefArray, int, RealArray], Any]
    set_time: Callable[[float], Any]
    set_states: Callable[[RealArray, int], Any]
    get_states: Callable[[RealArray, int], Any]
    get_derivatives: Callable[[RealArray, int], Any]
    get_indicators: Callable[[RealArray, int], Any]
    get_nominals: Callable[[RealArray, int], Any]
    directional: Callable[[RefArray, int, RefArray, int, RealArray, RealArray], Any]

    kind = "ModelExchange"  # or "CoSimulation"

    def __init__(self, path: Path, md: ModelDescription, directory: Path, log: LogBook) -> None:
        self.path, self.md, self.directory, self.log = path, md, directory, log
        self.broken = 0  # the worst status a call returned (>= 3: only freeing is allowed)

    def _load(self, cls: Callable[..., Any]) -> Any:
        """FMPy's wrapper ``cls`` of the FMU's library for this instance's interface (``ValueError`` if the
        library cannot be loaded)."""
        interface = self.md.model_exchange if self.kind == "ModelExchange" else self.md.co_simulation
        assert interface is not None
        cwd = os.getcwd()  # FMPy loads the library from its folder and stays there when loading fails
        try:
            return cls(guid=self.md.guid, unzipDirectory=str(self.directory),
                       modelIdentifier=interface.model_identifier, instanceName=self.path.stem)
        except Exception as exc:  # FMPy raises bare Exception and AttributeError here
            raise load_failure(self.path, exc) from None
        finally:
            os.chdir(cwd)

    def _instantiate(self, call: Callable[[], Any], which: str) -> None:
        """Run FMPy's instantiate ``call``; ``ValueError`` naming ``which`` and the FMU's log if it fails."""
        try:
            call()
        except Exception as exc:
            lines = self.log.take()
            raise ValueError(f"{self.path.name}: {which} failed" +
                             (f"; the FMU logged: {' | '.join(lines)}" if lines else f" ({exc})")) from None

    # -- typed values, set and read by variable (start values, discrete inputs, Integer/Boolean ports) --------
    def set_values(self, variables: Sequence[Variable], values: Sequence[float | int | bool]) -> None:
        raise NotImplementedError

    def get_values(self, variables: Sequence[Variable]) -> list[float]:
        raise NotImplementedError

    # -- modes ------------------------------------------------------------------------------------------------
    def enter_initialization(self, start_time: float, tolerance: float | None) -> None:
        raise NotImplementedError

    def exit_initialization(self) -> None:
        raise NotImplementedError

    def enter_event_mode(self) -> None:
        raise NotImplementedError

    def update_discrete(self) -> tuple[bool, bool, bool, float | None]:
        """One step of the event iteration, with fresh result fields: (again, terminate, states changed,
        next time event or None)."""
        raise NotImplementedError

    def enter_continuous(self) -> None:
        raise NotImplementedError

    def completed_step(self) -> tuple[bool, bool]:
        """(enter event mode, terminate) after an accepted integrator step."""
        raise NotImplementedError

    # -- Co-Simulation ----------------------------------------------------------------------------------------
    def do_step(self, t: float, h: float) -> bool:
        """Advance from t by h; whether the FMU asks to terminate."""
        raise NotImplementedError

    def output_derivatives(self, vrs: RefArray, n: int, order: int, out: RealArray) -> None:
        raise NotImplementedError

    def set_input_derivatives(self, vrs: RefArray, n: int, order: int, values: RealArray) -> None:
        raise NotImplementedError

    def get_state(self) -> object:
        raise NotImplementedError

    def set_state(self, state: object) -> None:
        raise NotImplementedError

    def free_state(self, state: object) -> None:
        raise NotImplementedError

    # -- errors and the end -----------------------------------------------------------------------------------
    def failure(self, exc: Exception, when: str = "") -> RuntimeError:
        """The message of a failed call (FMPy's FMICallException, or any other error in a call)."""
        function = getattr(exc, "function", None)
        status = getattr(exc, "status", None)
        if isinstance(status, int):
            self.broken = max(self.broken, status)
        lines = self.log.take()
        said = f"; the FMU logged: {' | '.join(lines)}" if lines else " (the FMU logged no message)"
        prefix = f"{self.path.name}: " + (f"{when}: " if when else "")
        if function is None:
            return RuntimeError(f"{prefix}{exc}{said if lines else ''}")
        label = STATUS[status] if isinstance(status, int) and 0 <= status < len(STATUS) else status
        return RuntimeError(f"{prefix}{function} returned {self._status_name(label)}{said}")

    def _status_name(self, label: object) -> str:
        return f"fmi{self.version}{label}"

    def release(self) -> None:
        """End the instance and delete its extracted files: fmiXTerminate unless a call failed, then free it
        (not after a fatal error, when the FMU may not be called at all)."""
        try:
            if self.broken < 4:
                if self.broken < 3:
                    try:
                        self._terminate()
                    except Exception:
                        pass
                self._free()
        finally:
            shutil.rmtree(self.directory, ignore_errors=True)

    def _terminate(self) -> None:
        raise NotImplementedError

    def _free(self) -> None:
        raise NotImplementedError

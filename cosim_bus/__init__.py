"""cosim-bus: co-simulation of black-box subsystems with conflicting boundary conditions.

A Boundary Condition Coordinator (BCC) owns the boundary variables z and drives the sliding variable s
to zero with discrete-time sliding-mode control, using only the subsystems' outputs, their time
derivatives and the highest derivative at trial values of z (Gu & Asada, 2004).

This module stays light: importing ``cosim_bus`` (or ``cosim_bus.numerics``) loads neither zenoh nor
pydantic nor msgpack, and the package root itself only the exception tree: the other public names are
imported where they are first used.
"""

from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import (
    ConfigError,
    CosimError,
    DivergenceError,
    NumericalError,
    ProtocolError,
    SingularJacobianError,
    SubsystemError,
    SubsystemUnavailable,
    TransportError,
)

if TYPE_CHECKING:
    from .api import Result, simulate
    from .protocol.messages import PROTOCOL_VERSION
    from .subsystem import Description, Input, Inputs, Output, Subsystem

__all__ = [
    "PROTOCOL_VERSION",
    "Result",
    "simulate",
    "ConfigError",
    "Description",
    "Input",
    "Inputs",
    "Output",
    "Subsystem",
    "CosimError",
    "DivergenceError",
    "NumericalError",
    "ProtocolError",
    "SingularJacobianError",
    "SubsystemError",
    "SubsystemUnavailable",
    "TransportError",
    "__version__",
]


#: the public names imported on first use, by the module that holds them: the command line (``cosim --help``)
#: and a service import the package without the API, and PROTOCOL_VERSION lives with the wire messages (pydantic)
_LAZY = {"Result": "api", "simulate": "api", "PROTOCOL_VERSION": "protocol.messages", "Description": "subsystem",
         "Input": "subsystem", "Inputs": "subsystem", "Output": "subsystem", "Subsystem": "subsystem"}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

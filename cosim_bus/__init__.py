"""cosim-bus: co-simulation of black-box subsystems with conflicting boundary conditions.

A Boundary Condition Coordinator (BCC) owns the boundary variables z and drives the sliding variable s
to zero with discrete-time sliding-mode control, using only the subsystems' outputs, their time
derivatives and the highest derivative at trial values of z (Gu & Asada, 2004).

This module stays light: importing ``cosim_bus`` (or ``cosim_bus.numerics``) loads neither zenoh nor
pydantic nor msgpack.
"""

from ._version import __version__
from .api import Result, simulate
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


def __getattr__(name: str) -> int:
    # PROTOCOL_VERSION lives with the wire messages (pydantic), which importing the package does not load
    if name == "PROTOCOL_VERSION":
        from .protocol.messages import PROTOCOL_VERSION

        return PROTOCOL_VERSION
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

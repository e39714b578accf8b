"""cosim-bus: co-simulation of black-box subsystems with conflicting boundary conditions.

A Boundary Condition Coordinator (BCC) owns the boundary variables z and drives the sliding variable s
to zero with discrete-time sliding-mode control, using only the subsystems' outputs, their time
derivatives and the highest derivative at trial values of z (Gu & Asada, 2004).

This module stays light: importing ``cosim_bus`` (or ``cosim_bus.numerics``) loads neither zenoh nor
pydantic nor msgpack.
"""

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

__version__ = "0.1.0"

#: Version of the wire protocol; the handshake refuses a subsystem speaking another one.
PROTOCOL_VERSION = 2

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

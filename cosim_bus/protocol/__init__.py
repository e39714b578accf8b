"""The wire protocol: pydantic messages and the msgpack codec (no I/O)."""

from .codec import decode, encode, pack
from .messages import (
    BatchReply,
    BatchRequest,
    Capabilities,
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    OutputInfo,
    PortInfo,
    RestoreReply,
    RestoreRequest,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    WindowFit,
    WindowSpec,
)

__all__ = [
    "BatchReply",
    "BatchRequest",
    "Capabilities",
    "DescribeReply",
    "DescribeRequest",
    "ErrorReply",
    "OutputInfo",
    "PortInfo",
    "RestoreReply",
    "RestoreRequest",
    "StepReply",
    "StepRequest",
    "TopReply",
    "TopRequest",
    "WindowFit",
    "WindowSpec",
    "decode",
    "encode",
    "pack",
]

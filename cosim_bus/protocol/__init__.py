"""The wire protocol: pydantic messages and the msgpack codec (no I/O).

The messages and the codec are imported on first use, so that :mod:`.keys` (the key expressions, which the
command line checks names with) comes without pydantic and msgpack.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .codec import decode, encode, pack
    from .messages import (
        BatchReply,
        BatchRequest,
        Capabilities,
        Checkpoint,
        DescribeReply,
        DescribeRequest,
        ErrorReply,
        OutputInfo,
        PortInfo,
        RestoreReply,
        RestoreRequest,
        RunRows,
        RunStatus,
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
    "Checkpoint",
    "DescribeReply",
    "DescribeRequest",
    "ErrorReply",
    "OutputInfo",
    "PortInfo",
    "RestoreReply",
    "RestoreRequest",
    "RunRows",
    "RunStatus",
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

_CODEC = ("decode", "encode", "pack")


def __getattr__(name: str) -> Any:
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from . import codec, messages

    value = getattr(codec if name in _CODEC else messages, name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})

"""Bytes <-> messages: msgpack around the pydantic models.

The one rule for arrays: a vector is a msgpack array of float64, a matrix an array of rows. Integers
and floats keep their msgpack types; NaN and infinities are representable (the receiver refuses them
where they are not allowed). Decoding never passes silently: any failure raises :class:`ProtocolError`
saying what was wrong.
"""

from __future__ import annotations

from typing import Any

import msgpack
from pydantic import BaseModel, TypeAdapter, ValidationError

from ..errors import ProtocolError
from .messages import Message

__all__ = ["encode", "decode", "MAX_MESSAGE_BYTES"]

#: Larger payloads are refused before unpacking.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024

_MESSAGE: TypeAdapter[Any] = TypeAdapter(Message)


def encode(message: BaseModel) -> bytes:
    """Encode a message to msgpack bytes."""
    return msgpack.packb(message.model_dump(mode="python"), use_bin_type=True)


def decode(data: bytes | bytearray | memoryview) -> Any:
    """Decode msgpack bytes to a message of the protocol.

    Raises
    ------
    ProtocolError
        If the payload is too large, is not msgpack, or does not match any message schema.
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the limit of {MAX_MESSAGE_BYTES}",
                            code="too_large")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise ProtocolError(f"payload is not valid msgpack ({type(exc).__name__}: {exc})",
                            code="malformed") from exc
    if not isinstance(obj, dict) or "kind" not in obj:
        raise ProtocolError("payload is not a message: expected a map with a 'kind' field", code="malformed")
    try:
        return _MESSAGE.validate_python(obj)
    except ValidationError as exc:
        details = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '<message>'}: {e['msg']}" for e in exc.errors()[:5]
        )
        raise ProtocolError(f"message of kind {obj.get('kind')!r} does not match the schema: {details}",
                            code="schema") from exc

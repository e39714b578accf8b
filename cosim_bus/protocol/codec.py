"""Bytes <-> messages: msgpack around the pydantic models.

The one rule for arrays: a vector is a msgpack array of float64, a matrix an array of rows. Integers
and floats keep their msgpack types; NaN and infinities are representable (the receiver refuses them
where they are not allowed). Decoding never passes silently: any failure raises :class:`ProtocolError`
saying what was wrong.
"""

from __future__ import annotations

from functools import cache
from typing import Any, get_args

import msgpack
from pydantic import BaseModel, TypeAdapter, ValidationError
from pydantic_core import PydanticUndefined

from ..errors import ProtocolError
from .messages import Message

__all__ = ["encode", "pack", "decode", "MAX_MESSAGE_BYTES"]

#: Larger payloads are refused before unpacking.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024

_MESSAGE: TypeAdapter[Any] = TypeAdapter(Message)
#: The ``kind`` tags of the protocol, read off the members of the ``Message`` union.
_KINDS: tuple[str, ...] = tuple(m.model_fields["kind"].default for m in get_args(get_args(Message)[0]))


def encode(message: BaseModel) -> bytes:
    """Encode a message to msgpack bytes."""
    data: bytes = msgpack.packb(message.model_dump(mode="python"), use_bin_type=True)
    return data


@cache
def _layout(model: type[BaseModel]) -> tuple[tuple[str, Any, Any], ...]:
    """(name, default, default factory) of each field of ``model``, in the order ``model_dump`` gives them."""
    return tuple((name, f.default, f.default_factory) for name, f in model.model_fields.items())


def pack(model: type[BaseModel], **fields: Any) -> bytes:
    """The bytes of ``encode(model(**fields))`` without building the model: for the messages of every step.

    The caller vouches that the fields are valid (the receiver validates them anyway); nested models are
    given as dicts with every field, in their own field order; numbers as Python ints and floats. A test
    checks that the bytes equal those of :func:`encode`.
    """
    out = {}
    for name, default, factory in _layout(model):
        if name in fields:
            out[name] = fields.pop(name)
        elif default is not PydanticUndefined:
            out[name] = default
        elif factory is not None:
            out[name] = factory()
        else:
            raise TypeError(f"{model.__name__}: missing field {name!r}")
    if fields:
        raise TypeError(f"{model.__name__}: unknown fields {', '.join(fields)}")
    data: bytes = msgpack.packb(out, use_bin_type=True)
    return data


def decode(data: bytes | bytearray | memoryview) -> Any:
    """Decode msgpack bytes to a message of the protocol.

    Raises
    ------
    ProtocolError
        If the payload is too large (code ``too_large``), is not msgpack or not a map with a ``kind``
        (``malformed``), has a kind this side does not know (``unknown_kind``), or does not match the
        schema of its kind (``schema``).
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
    if not isinstance(obj["kind"], str) or obj["kind"] not in _KINDS:
        raise ProtocolError(f"unknown message kind {obj['kind']!r}; this side knows: {', '.join(_KINDS)}",
                            code="unknown_kind")
    try:
        # strict: msgpack carries real types, so a string "0.5" for a float or true for an integer is an
        # error, not something to coerce (an integer for a float is still fine)
        return _MESSAGE.validate_python(obj, strict=True)
    except ValidationError as exc:
        details = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '<message>'}: {e['msg']}" for e in exc.errors()[:5]
        )
        raise ProtocolError(f"message of kind {obj.get('kind')!r} does not match the schema: {details}",
                            code="schema") from exc

"""Answering a :class:`~cosim_bus.protocol.messages.BatchRequest`: the step or top requests of several
subsystems that one process serves, in one query (pure: the answers come from a callback)."""

from __future__ import annotations

from collections.abc import Callable, Collection

from ..errors import ProtocolError
from .codec import decode, encode, pack
from .messages import BatchReply, BatchRequest, ErrorReply

__all__ = ["handle_batch"]


def handle_batch(payload: bytes, answer: Callable[[str, bytes, str], bytes], names: Collection[str]) -> bytes:
    """Answer a :class:`BatchRequest` to the subsystems ``names`` that this process serves.

    ``answer(name, request, phase)`` answers one request as that subsystem's own queryable would, so a
    batched request and a single one get the same reply. A batch that cannot be read, or that names a
    subsystem served elsewhere, gets an :class:`ErrorReply` and nothing is answered.
    """
    run_id = ""
    try:
        msg = decode(payload)
        run_id = getattr(msg, "run_id", "")
        if not isinstance(msg, BatchRequest):
            raise ProtocolError(f"this key serves batch requests, got {msg.kind!r}", code="wrong_kind")
        elsewhere = sorted(n for n in msg.requests if n not in names)
        if elsewhere:
            raise ProtocolError(f"this process serves {', '.join(sorted(names))}, not {', '.join(elsewhere)}",
                                code="wrong_subsystem")
    except ProtocolError as exc:
        return encode(ErrorReply(run_id=run_id, code=exc.code, message=str(exc)))
    replies = {name: answer(name, data, msg.phase) for name, data in msg.requests.items()}
    return pack(BatchReply, run_id=msg.run_id, replies=replies)

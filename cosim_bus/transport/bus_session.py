"""Joining the Zenoh bus: :class:`BusOptions`, the Zenoh configuration they make, :func:`open_session` (Zenoh's
errors turned into :class:`~cosim_bus.errors.TransportError`) and :func:`linked`."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from ..errors import TransportError

__all__ = ["BusOptions", "zenoh_config", "open_session", "linked"]


@dataclass(frozen=True)
class BusOptions:
    """How to join the bus; each field maps onto the Zenoh configuration as in zenoh's own tools."""

    mode: str | None = None  # peer | client | router; None: the config file's or Zenoh's default (peer)
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    multicast: bool = False
    extra: tuple[tuple[str, Any], ...] = field(default=())  # (json5 path, value) pairs
    retry: float = 0.0  # seconds to keep trying when no router answers yet (client mode)

    def describe(self) -> str:
        parts = [f"mode {self.mode or 'peer'}"]
        if self.connect:
            parts.append(f"connect {', '.join(self.connect)}")
        if self.listen:
            parts.append(f"listen {', '.join(self.listen)}")
        if self.config_file:
            parts.append(f"config {self.config_file}")
        return "; ".join(parts)


def zenoh_config(opts: BusOptions) -> zenoh.Config:
    """The Zenoh configuration for ``opts`` (flags override the config file)."""
    try:
        conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
        if opts.mode:
            conf.insert_json5("mode", json.dumps(opts.mode))
        if opts.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
        if opts.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(opts.multicast)))
        if not opts.multicast and not opts.connect and not opts.config_file:
            # nothing to scout and nobody to connect to (cosim run's own router): opening the session need not
            # wait the scouting delay (0.5 s by default) for peers that cannot come
            conf.insert_json5("scouting/delay", "0")
        # Shared memory gives no gain here and misbehaves under CPU stalls.
        conf.insert_json5("transport/shared_memory/enabled", "false")
        for path, value in opts.extra:
            conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid Zenoh configuration ({opts.describe()}): {exc}") from exc
    return conf


def open_session(opts: BusOptions, report: Callable[[str], None] | None = None) -> zenoh.Session:
    """Open a Zenoh session, or raise :class:`TransportError` saying what to check.

    With ``opts.retry`` > 0 a refused connection is retried with backoff for that many seconds, so a
    service started before its router waits for it.
    """
    deadline = time.monotonic() + opts.retry
    delay, told = 0.2, False
    while True:
        try:
            return zenoh.open(zenoh_config(opts))
        except zenoh.ZError as exc:
            if time.monotonic() + delay >= deadline:
                raise _open_failed(opts, exc) from exc
            if report is not None and not told:
                report(f"no router reachable yet at {', '.join(opts.connect) or '?'}; "
                       f"retrying for up to {opts.retry:g} s")
                told = True
            time.sleep(delay)
            delay = min(2.0, delay * 1.5)


def _open_failed(opts: BusOptions, exc: Exception) -> TransportError:
    hint = ""
    if opts.connect:
        hint = (f" Is a router listening at {', '.join(opts.connect)}? Start one with "
                f"`cosim router --listen {opts.connect[0]}`, or check TLS certificates and credentials.")
    elif opts.listen:
        hint = f" Is {', '.join(opts.listen)} already in use?"
    reason = str(exc).split(" at /")[0].rstrip("!. ")  # drop the Rust source location
    return TransportError(f"cannot open a Zenoh session ({opts.describe()}): {reason}.{hint}")


def linked(session: zenoh.Session) -> bool:
    """Whether the session is connected to at least one router or peer."""
    try:
        return bool(list(session.info.routers_zid()) or list(session.info.peers_zid()))
    except zenoh.ZError:
        return False



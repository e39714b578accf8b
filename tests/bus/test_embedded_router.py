"""``cosim run``'s own router: a port found free can be taken before the router binds it (another ``cosim run``
starting at the same moment, as in a parameter sweep); the router then takes the next free port."""

from __future__ import annotations

import socket

import pytest

from cosim_bus.errors import TransportError
from cosim_bus.runtime import distributed

from .conftest import free_port


def _taken() -> tuple[socket.socket, int]:
    s = socket.socket()
    s.bind(("127.0.0.1", free_port()))
    s.listen()
    return s, s.getsockname()[1]


def test_a_port_taken_meanwhile_is_passed_over(monkeypatch):
    held, busy = _taken()
    spare = free_port()
    ports = iter([busy, spare])
    monkeypatch.setattr(distributed, "free_port", lambda host="127.0.0.1": next(ports))
    try:
        session, locator = distributed._embedded_router()
        try:
            assert locator == f"tcp/127.0.0.1:{spare}"
        finally:
            session.close()
    finally:
        held.close()


def test_it_gives_up_after_a_few_ports_naming_the_last(monkeypatch):
    taken = [_taken() for _ in range(3)]
    ports = iter(p for _, p in taken)
    monkeypatch.setattr(distributed, "free_port", lambda host="127.0.0.1": next(ports))
    try:
        with pytest.raises(TransportError, match=f"127.0.0.1:{taken[-1][1]}.*in use"):
            distributed._embedded_router(tries=3)
    finally:
        for s, _ in taken:
            s.close()

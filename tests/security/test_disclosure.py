"""Disclosure audit: during a real run, no private state value crosses the bus.

    cosim router ── tcp/127.0.0.1:R ── tap (this test: records every byte both ways) ── tcp/127.0.0.1:T
                                                                      ├── cosim serve paper_a.py --name A
                                                                      ├── cosim serve paper_b.py --name B
                                                                      └── cosim coordinate fig6a.toml
    observer (this test) ── subscribes to ** on the router

The paper's subsystems have the state x = (x1, x2, x3) with y = x1: y and y' = x2 are disclosed by design
(they are the outputs and their derivative), x3 is private. The states are taken from the same run in
memory (bit-identical results); every x1 and x2 after a step is found on the wire as a msgpack float64 (so
the tap sees the traffic, uncompressed), and no x3 is, in the queries, replies and publications alike.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
from pathlib import Path

import numpy as np
import zenoh

from cosim_bus.errors import ProtocolError
from cosim_bus.protocol import decode
from cosim_bus.runtime.local import memory_coordinator
from cosim_bus.runtime.results import read_results
from cosim_bus.transport.zenoh_bus import BusOptions, open_session

from ..bus.conftest import Processes, cosim, free_port, wait_port
from ..conftest import paper_system

RUN = "audit"


class Tap:
    """A TCP relay from a listening port to the router that keeps a copy of everything it relays."""

    def __init__(self, target: int) -> None:
        self.target = target
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.data = bytearray()
        self._lock = threading.Lock()
        self._sockets: list[socket.socket] = [self.listener]
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return  # closed
            upstream = socket.create_connection(("127.0.0.1", self.target))
            with self._lock:
                self._sockets += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                t = threading.Thread(target=self._pump, args=(a, b), daemon=True)
                self._threads.append(t)
                t.start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        while True:
            try:
                chunk = src.recv(65536)
                if not chunk:
                    break
                with self._lock:
                    self.data += chunk
                dst.sendall(chunk)
            except OSError:
                break
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        with self._lock:
            sockets = list(self._sockets)
        for s in sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()
        for t in self._threads:
            t.join(5)

    def captured(self) -> bytes:
        with self._lock:
            return bytes(self.data)


def _states(tmp_path: Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The state of A and B after every step of the run, and its results, from the same run in memory."""
    co = memory_coordinator(paper_system("fig6a"), run_id=RUN)
    co.handshake()
    states: dict[str, list[np.ndarray]] = {}
    for name, service in co.transport.services.items():
        sub = service._sub
        step = sub.step

        def recorded(t, dt, u, sub=sub, step=step, name=name):
            step(t, dt, u)
            states.setdefault(name, []).append(sub._x.copy())

        sub.step = recorded
    co.run(tmp_path / "memory")
    return {n: np.array(v) for n, v in states.items()}, np.array(read_results(tmp_path / "memory" / "results.csv")[1])


def _kind(payload: bytes) -> str | None:
    """The kind of a published protocol message (None: not one)."""
    try:
        return str(decode(payload).kind)
    except ProtocolError:
        return None


def _on_wire(value: float) -> bytes:
    return b"\xcb" + struct.pack(">d", value)  # a msgpack float64


def test_no_private_state_crosses_the_bus(procs: Processes, tmp_path):
    port = free_port()
    procs.start(["router", "--listen", f"tcp/127.0.0.1:{port}"], "router")
    wait_port(port)
    tap = Tap(port)
    published: list[bytes] = []
    try:
        with open_session(BusOptions(mode="client", connect=(f"tcp/127.0.0.1:{port}",))) as observer:
            sub = observer.declare_subscriber("**", lambda s: published.append(s.payload.to_bytes()),
                                              allowed_origin=zenoh.Locality.REMOTE)
            via = f"tcp/127.0.0.1:{tap.port}"
            for name in ("A", "B"):
                procs.start(["serve", f"services/paper_{name.lower()}.py:Subsystem{name}", "--name", name,
                             "--run", RUN, "--mode", "client", "--connect", via], name)
            proc = cosim("coordinate", "examples/paper/fig6a.toml", "--run", RUN, "--mode", "client", "--connect",
                         via, "--out", str(tmp_path / "bus"), "--no-plots", "--stop-services")
            assert proc.returncode == 0, proc.stdout + proc.stderr
            for p in procs.procs[1:]:
                assert p.wait(10) == 0  # stopped: everything they sent went through the tap
            sub.undeclare()
    finally:
        tap.close()
    wire = tap.captured()
    states, memory = _states(tmp_path)
    np.testing.assert_array_equal(np.array(read_results(tmp_path / "bus" / "results.csv")[1]), memory)
    texts = b"\n".join(published)
    assert any(_kind(p) == "run_rows" for p in published)  # the observer saw the coordinator's rows
    for name, x in states.items():
        assert x.shape == (100, 3)
        # disclosed by design: y = x1 and y' = x2 of every step, in the step replies
        assert all(_on_wire(v) in wire for v in x[:, 0]), name
        assert all(_on_wire(v) in wire for v in x[:, 1]), name
        # private: x3 never, as a number in a message or as text in a published row
        assert [v for v in x[:, 2] if _on_wire(v) in wire] == [], name
        assert [v for v in x[:, 2] if _on_wire(v) in texts or (len(repr(v)) >= 12 and repr(v).encode() in texts)] \
            == [], name

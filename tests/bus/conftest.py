"""Processes on a real Zenoh bus: a router on a free loopback port (multicast scouting off), services and
coordinators started as ``cosim`` commands. Every process a test starts is ended by its PID."""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
COSIM = [sys.executable, "-m", "cosim_bus.cli"]


#: Each test worker (pytest-xdist's gw0, gw1, ...; a run without workers too) draws its ports from a range of
#: its own, below the kernel's ephemeral ports (32768 and up here), where the routers of `cosim run` and
#: every client connection get theirs: a port one worker found free cannot be taken meanwhile by another
#: worker's router or connection, and a test never reaches a router it did not start.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
_SPAN = 1500
_BASE = 20000 + _SPAN * (int(_WORKER[2:]) + 1 if _WORKER[2:].isdigit() else 0)
_handed: set[int] = set()


def free_port() -> int:
    """A loopback port that is free now, in this worker's range, and not handed out before by this worker."""
    for port in random.sample(range(_BASE, _BASE + _SPAN), _SPAN):
        if port in _handed:
            continue
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        _handed.add(port)
        return port
    raise RuntimeError(f"no free loopback port left in {_BASE}..{_BASE + _SPAN - 1}")


def wait_port(port: int, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


class Processes:
    """Starts commands and ends exactly those, by PID."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, args: list[str], name: str) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")
        proc = subprocess.Popen(COSIM + args, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        log.close()
        self.procs.append(proc)
        return proc

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    logs = tmp_path / "logs"
    logs.mkdir()
    ps = Processes(logs)
    try:
        yield ps
    finally:
        ps.stop_all()


@pytest.fixture
def router(procs: Processes) -> str:
    """A ``cosim router`` on a free loopback port; its locator."""
    port = free_port()
    proc = procs.start(["router", "--listen", f"tcp/127.0.0.1:{port}"], "router")
    wait_port(port)
    assert proc.poll() is None, procs.log("router")  # it is our router that listens there
    return f"tcp/127.0.0.1:{port}"


def cosim(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run a cosim command to completion."""
    return subprocess.run(COSIM + list(args), cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)

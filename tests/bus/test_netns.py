"""Four "hosts" on one machine: router, A, B and the coordinator each in its own network namespace.

    ns A  10.231.1.2 ──veth── 10.231.1.1 ┐
    ns B  10.231.2.2 ──veth── 10.231.2.1 ├ ns R: cosim router
    ns C  10.231.3.2 ──veth── 10.231.3.1 ┘
    (coordinator)

The addresses exist only inside namespaces this test creates (no default route, nothing leaves) and are
deleted afterwards. Skipped where namespaces cannot be created (not root, no iproute2).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid

import numpy as np
import pytest

from cosim_bus.runtime.results import read_results

from .conftest import COSIM, ROOT, cosim


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture
def namespaces():
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("network namespaces need root and iproute2")
    tag = uuid.uuid4().hex[:5]
    names = {role: f"cb{tag}{role}" for role in "RABC"}
    made: list[str] = []
    try:
        for ns in names.values():
            try:
                _ip("netns", "add", ns)
            except subprocess.CalledProcessError as exc:
                pytest.skip(f"cannot create a network namespace here: {exc.stderr.decode().strip()}")
            made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        for i, role in enumerate("ABC", start=1):
            r_end, h_end = f"cb{tag}r{i}", f"cb{tag}h{i}"
            _ip("link", "add", r_end, "type", "veth", "peer", "name", h_end)
            _ip("link", "set", r_end, "netns", names["R"])
            _ip("link", "set", h_end, "netns", names[role])
            _ip("-n", names["R"], "addr", "add", f"10.231.{i}.1/24", "dev", r_end)
            _ip("-n", names[role], "addr", "add", f"10.231.{i}.2/24", "dev", h_end)
            _ip("-n", names["R"], "link", "set", r_end, "up")
            _ip("-n", names[role], "link", "set", h_end, "up")
        yield names
    finally:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def test_four_hosts_in_namespaces(namespaces, tmp_path):
    def in_ns(role: str, *args: str) -> list[str]:
        return ["ip", "netns", "exec", namespaces[role], *COSIM, *args]

    procs = []
    logs = []
    try:
        def start(role: str, *args: str) -> None:
            log = open(tmp_path / f"{role}.log", "wb")
            logs.append(log)
            procs.append(subprocess.Popen(in_ns(role, *args), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL))

        start("R", "router", "--listen", "tcp/10.231.1.1:7447", "--listen", "tcp/10.231.2.1:7447",
              "--listen", "tcp/10.231.3.1:7447")
        start("A", "serve", "services/paper_a.py:SubsystemA", "--name", "A", "--run", "ns", "--mode", "client",
              "--connect", "tcp/10.231.1.1:7447")
        start("B", "serve", "services/paper_b.py:SubsystemB", "--name", "B", "--run", "ns", "--mode", "client",
              "--connect", "tcp/10.231.2.1:7447")
        out = tmp_path / "out"
        proc = subprocess.run(in_ns("C", "coordinate", "examples/paper/fig9b.toml", "--run", "ns", "--mode",
                                    "client", "--connect", "tcp/10.231.3.1:7447", "--out", str(out),
                                    "--no-plots", "--stop-services", "--set", "coordinator.zquery=exact"),
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert procs[1].wait(10) == 0 and procs[2].wait(10) == 0  # the services were told to stop
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
        for log in logs:
            log.close()
    mem = cosim("run", "examples/paper/fig9b.toml", "--transport", "memory", "--out", str(tmp_path / "mem"),
                "--no-plots", "--set", "coordinator.zquery=exact")
    assert mem.returncode == 0
    a = np.array(read_results(out / "results.csv")[1])
    b = np.array(read_results(tmp_path / "mem" / "results.csv")[1])
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, equal_nan=True)

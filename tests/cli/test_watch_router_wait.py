"""A watcher in client mode started before its router says that it waits, as ``cosim serve`` and ``cosim
coordinate`` do, and then fails naming what to check."""

from __future__ import annotations

import socket
import subprocess
import sys


def test_cosim_watch_says_it_waits_for_a_router(tmp_path):
    with socket.socket() as s:  # a loopback port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    locator = f"tcp/127.0.0.1:{port}"
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "watch", "demo", "--mode", "client", "--connect",
                           locator, "--router-wait", "2", "--timeout", "2"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1
    assert proc.stdout.splitlines()[0] == f"cosim watch: no router reachable yet at {locator}; retrying for up to 2 s"
    assert f"Is a router listening at {locator}?" in proc.stderr

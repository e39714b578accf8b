"""Signals: SIGTERM and SIGHUP stop ``cosim run`` as Ctrl-C does (children stopped, summary.json naming the
signal, completed steps kept, exit code 128 + the signal's number); SIGKILL to ``cosim run`` takes its
services with it (parent-death signal); ``cosim serve`` and ``cosim router`` stop cleanly (exit 0) on SIGTERM
and SIGHUP. Real processes on loopback, multicast scouting off; every process started here is ended by PID.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cosim_bus.runtime.results import read_results

from .conftest import Processes, free_port, wait_port

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux: /proc, parent-death signal")

SYSTEM = "examples/paper/fig6a.toml"
A = "services/paper_a.py:SubsystemA"
B = "services/paper_b.py:SubsystemB"


def gone(pid: int) -> bool:
    """Ended: no such process, or a zombie nobody has reaped yet (an orphan's, under some inits)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return True
    return state in ("Z", "X")


def wait_gone(pids: list[int], timeout: float = 6.0) -> list[int]:
    """The pids still running after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(gone(p) for p in pids):
            return []
        time.sleep(0.05)
    return [p for p in pids if not gone(p)]


def kill_pid(pid: int) -> None:
    try:
        if not gone(pid):
            os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


class Started(Processes):
    """The commands a test starts, and the children ``cosim run`` says it started: all killed by PID at the
    end, whatever happened."""

    def __init__(self, log_dir: Path) -> None:
        super().__init__(log_dir)
        self.children: list[int] = []

    def wait_for(self, name: str, pattern: str, proc: subprocess.Popen[bytes], timeout: float = 30.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while True:
            found = re.search(pattern, self.log(name))
            if found:
                return found
            assert proc.poll() is None, f"{name} ended (code {proc.returncode}):\n{self.log(name)}"
            assert time.monotonic() < deadline, f"no {pattern!r} in the log of {name} after {timeout} s"
            time.sleep(0.05)

    def end_all(self) -> None:
        for pid in self.children:
            kill_pid(pid)
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()


@pytest.fixture
def started(tmp_path: Path) -> Iterator[Started]:
    logs = tmp_path / "logs"
    logs.mkdir()
    s = Started(logs)
    try:
        yield s
    finally:
        s.end_all()


def rows_in(path: Path) -> int:
    try:
        with open(path) as f:
            return sum(1 for _ in f) - 1
    except FileNotFoundError:
        return 0


def long_run(started: Started, out: Path) -> tuple[subprocess.Popen[bytes], list[int]]:
    """``cosim run`` of a run far too long to end by itself, once it has completed 20 steps; its children."""
    run = started.start(["run", SYSTEM, "--set", "run.t_end=100000", "--out", str(out), "--no-plots"], "run")
    line = started.wait_for("run", r"started A \(pid (\d+)\), B \(pid (\d+)\)", run)
    started.children += [int(line.group(1)), int(line.group(2))]
    deadline = time.monotonic() + 60
    while rows_in(out / "results.csv") < 20:
        assert run.poll() is None, started.log("run")
        assert time.monotonic() < deadline, "fewer than 20 rows after 60 s"
        time.sleep(0.02)
    return run, started.children


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_signal_stops_cosim_run_like_ctrl_c(sig, started: Started, tmp_path: Path):
    out = tmp_path / "out"
    run, children = long_run(started, out)
    signum = getattr(signal, sig)
    run.send_signal(signum)
    code = run.wait(15)
    assert code == 128 + signum, started.log("run")
    assert wait_gone(children) == [], f"children of cosim run still running:\n{started.log('run')}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert summary["message"].startswith(f"stopped by {sig} at step {summary['steps']} "), summary["message"]
    assert "results up to there are kept" in summary["message"]
    _header, rows = read_results(out / "results.csv")
    assert summary["steps"] >= 19  # the 20 rows seen: step 0 and 19 steps
    assert len(rows) == summary["steps"] + 1
    assert [r[0] for r in rows] == pytest.approx([0.1 * k for k in range(len(rows))], abs=1e-9)
    assert f"failed: stopped by {sig}" in started.log("run")
    for name in ("A", "B"):  # they were told to stop, and did so cleanly
        assert f"cosim serve: {name} stopped after" in (out / "logs" / f"{name}.log").read_text()


def test_sigterm_before_step_0_writes_the_summary_and_stops_the_children(started: Started, tmp_path: Path):
    out = tmp_path / "out"
    run = started.start(["run", SYSTEM, "--set", "run.t_end=100000", "--out", str(out), "--no-plots"], "run")
    line = started.wait_for("run", r"started A \(pid (\d+)\), B \(pid (\d+)\)", run)
    started.children += [int(line.group(1)), int(line.group(2))]
    run.send_signal(signal.SIGTERM)  # the children are still starting
    assert run.wait(15) == 128 + signal.SIGTERM, started.log("run")
    assert wait_gone(started.children) == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert summary["message"].startswith("stopped by SIGTERM"), summary["message"]


def test_sigkill_of_cosim_run_takes_its_services_with_it(started: Started, tmp_path: Path):
    out = tmp_path / "out"
    run, _ = long_run(started, out)
    run.kill()
    assert run.wait(30) == -signal.SIGKILL
    # every service process it started, also one it started again (a service whose liveliness lapsed on a
    # loaded machine is restarted under a new pid, appending to the same log): ended by PID at the end
    services = sorted({int(pid) for pid in re.findall(r"\(pid (\d+)\)", started.log("run"))})
    started.children += [pid for pid in services if pid not in started.children]
    logs = {name: out / "logs" / f"{name}.log" for name in ("A", "B")}
    # the parent-death signal is a SIGTERM: they stop cleanly, closing their session with the router gone (it
    # was the killed process's), which takes a while on a loaded machine
    deadline = time.monotonic() + 30
    while True:
        running = [pid for pid in services if not gone(pid)]
        unclean = [name for name, log in logs.items() if f"cosim serve: {name} stopped after" not in log.read_text()]
        if not running and not unclean:
            break
        assert time.monotonic() < deadline, (
            f"30 s after cosim run was killed: services {running} still running, {unclean} not stopped cleanly\n"
            + "\n".join(f"{name}.log:\n{log.read_text()}" for name, log in logs.items()))
        time.sleep(0.05)


def test_serve_with_a_parent_pid_that_is_not_its_parent_refuses(started: Started):
    proc = started.start(["serve", A, "--name", "A", "--run", "s0", "--parent-pid", str(os.getpid() + 1)], "serve")
    assert proc.wait(30) == 1
    assert "is not its parent" in started.log("serve")


def test_sigterm_stops_cosim_coordinate_and_its_services(started: Started, tmp_path: Path):
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    started.start(["router", "--listen", router], "router")
    wait_port(port)
    services = [started.start(["serve", target, "--name", name, "--run", "c1", "--mode", "client",
                               "--connect", router], name) for name, target in (("A", A), ("B", B))]
    out = tmp_path / "out"
    co = started.start(["coordinate", SYSTEM, "--run", "c1", "--mode", "client", "--connect", router,
                        "--out", str(out), "--no-plots", "--stop-services", "--set", "run.t_end=100000"],
                       "coordinator")
    deadline = time.monotonic() + 60
    while rows_in(out / "results.csv") < 20:
        assert co.poll() is None, started.log("coordinator")
        assert time.monotonic() < deadline, "fewer than 20 rows after 60 s"
        time.sleep(0.02)
    co.send_signal(signal.SIGTERM)
    assert co.wait(15) == 128 + signal.SIGTERM, started.log("coordinator")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert summary["message"].startswith(f"stopped by SIGTERM at step {summary['steps']} "), summary["message"]
    assert rows_in(out / "results.csv") == summary["steps"] + 1
    for proc in services:  # --stop-services: told at the end, as after any run
        assert proc.wait(10) == 0


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_serve_and_router_stop_cleanly(sig, started: Started):
    port = free_port()
    router = started.start(["router", "--listen", f"tcp/127.0.0.1:{port}"], "router")
    wait_port(port)
    started.wait_for("router", "cosim router: listening", router)
    serve = started.start(["serve", A, "--name", "A", "--run", "s1", "--mode", "client",
                           "--connect", f"tcp/127.0.0.1:{port}"], "serve")
    started.wait_for("serve", "waiting for requests", serve)
    signum = getattr(signal, sig)
    serve.send_signal(signum)
    assert serve.wait(10) == 0, started.log("serve")
    assert "cosim serve: A stopped after 0 requests" in started.log("serve")
    router.send_signal(signum)
    assert router.wait(10) == 0, started.log("router")
    assert "cosim router: stopped" in started.log("router")

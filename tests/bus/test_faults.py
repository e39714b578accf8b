"""Faults of a distributed run: a subsystem killed or hung mid-run, the router restarting or gone, a
service started before its router. Real processes on loopback; results.csv is checked after the fault.

    router ── A (tests/bus/slow.py:SlowA, 10 ms per step), B, and the coordinator, each a `cosim` command
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

import numpy as np
import pytest

from cosim_bus.runtime.results import read_results

from .conftest import COSIM, ROOT, Processes, cosim, free_port, wait_port

SLOW_A = "tests/bus/slow.py:SlowA"
CKPT_A = "tests/bus/slow.py:CheckpointedSlowA"
B = "services/paper_b.py:SubsystemB"
SYSTEM = "examples/paper/fig6a.toml"


def rows_in(path) -> int:
    try:
        with open(path) as f:
            return sum(1 for _ in f) - 1
    except FileNotFoundError:
        return 0


def wait_rows(path, n: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while rows_in(path) < n:
        assert proc.poll() is None, "the coordinator ended before the fault"
        assert time.monotonic() < deadline, f"fewer than {n} rows after {timeout} s"
        time.sleep(0.02)


def start_services(procs: Processes, router: str, run: str):
    a = procs.start(["serve", SLOW_A, "--name", "A", "--run", run, "--mode", "client", "--connect", router], "A")
    b = procs.start(["serve", B, "--name", "B", "--run", run, "--mode", "client", "--connect", router], "B")
    return a, b


def start_coordinator(procs: Processes, router: str, run: str, out, *extra: str) -> subprocess.Popen:
    return procs.start(["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router,
                        "--out", str(out), "--no-plots", "--stop-services", "--set", "run.t_end=40",
                        "--set", "subsystem.A.parameters.delay=0.01", *extra], "coordinator")


def own_router(procs: Processes) -> tuple[str, subprocess.Popen]:
    """A router this test may kill: its locator and its process."""
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    proc = procs.start(["router", "--listen", router], "router")
    wait_port(port)
    return router, proc


def check_kept_rows(out, summary):
    _header, rows = read_results(out / "results.csv")
    assert len(rows) == summary["steps"] + 1 == summary["failed_step"] + 1
    assert [r[0] for r in rows] == pytest.approx([0.1 * k for k in range(len(rows))], abs=1e-9)
    assert np.all(np.isfinite(np.array(rows)[:, 1:-1]))


@pytest.mark.parametrize("fault", ["kill", "hang"])
def test_lost_subsystem_stops_the_run_and_keeps_every_step(fault, procs: Processes, router, tmp_path):
    a, b = start_services(procs, router, "f1")
    out = tmp_path / "out"
    co = start_coordinator(procs, router, "f1", out)
    wait_rows(out / "results.csv", 30, co)
    t_fault = time.monotonic()
    os.kill(a.pid, signal.SIGKILL if fault == "kill" else signal.SIGSTOP)
    try:
        assert co.wait(20) == 1
        detected = time.monotonic() - t_fault
    finally:
        if fault == "hang":
            os.kill(a.pid, signal.SIGCONT)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["subsystem"] == "A"
    step = summary["failed_step"]
    assert f"failed at step {step} " in summary["message"]
    gone = "subsystem A is gone: no reply to the step request (after "
    if fault == "kill":
        assert gone in summary["message"] and "its liveliness token was lost" in summary["message"]
        assert detected < 3.0
    else:
        # whichever comes first: the 2 s reply deadline, or the end of the hung side's 2 s lease
        assert ("subsystem A did not answer the step request within 2 s: it is hung" in summary["message"]
                or (gone in summary["message"] and "hung past its lease" in summary["message"]))
        assert 1.5 < detected < 5.0
    check_kept_rows(out, summary)
    assert b.wait(10) == 0  # the other service was told to stop
    assert "B stopped after" in procs.log("B")
    assert "failed at step" in procs.log("coordinator")


def test_router_restart_mid_run_is_ridden_out(procs: Processes, tmp_path):
    router, first = own_router(procs)
    start_services(procs, router, "f2")
    out = tmp_path / "out"
    co = start_coordinator(procs, router, "f2", out, "--set", "coordinator.zquery=exact")
    wait_rows(out / "results.csv", 40, co)
    os.kill(first.pid, signal.SIGKILL)
    first.wait()
    time.sleep(0.5)
    procs.start(["router", "--listen", router], "router2")
    assert co.wait(90) == 0, procs.log("coordinator")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 400
    assert len(summary["interruptions"]) >= 1 and summary["interruptions"][0]["cause"] == "router"
    assert "rode out" in summary["message"]
    log = procs.log("coordinator")
    assert "lost the connection to the router at step" in log and "the router is back after" in log
    # nothing was stepped twice or skipped: the same numbers as an uninterrupted run in memory
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots",
                "--set", "run.t_end=40", "--set", "coordinator.zquery=exact")
    assert mem.returncode == 0
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]),
                               np.array(read_results(tmp_path / "mem" / "results.csv")[1]), rtol=0, atol=1e-12,
                               equal_nan=True)


def test_router_gone_fails_cleanly(procs: Processes, tmp_path):
    router, r = own_router(procs)
    start_services(procs, router, "f3")
    out = tmp_path / "out"
    co = start_coordinator(procs, router, "f3", out, "--reconnect", "2")
    wait_rows(out / "results.csv", 30, co)
    os.kill(r.pid, signal.SIGKILL)
    assert co.wait(30) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "lost the connection to the router during the step request of step" in summary["message"]
    assert "did not come back within 2 s" in summary["message"]
    check_kept_rows(out, summary)


def wait_log(procs: Processes, name: str, proc: subprocess.Popen, text: str, timeout: float = 30.0) -> None:
    """Wait until the log of ``name`` holds ``text``, failing if its process ends first or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while text not in procs.log(name):
        assert proc.poll() is None, f"{name} ended (code {proc.returncode}) before saying {text!r}:\n{procs.log(name)}"
        assert time.monotonic() < deadline, f"no {text!r} in the log of {name} after {timeout:g} s:\n{procs.log(name)}"
        time.sleep(0.05)


def test_service_started_before_its_router_waits(procs: Processes, tmp_path):
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    a = procs.start(["serve", "services/paper_a.py:SubsystemA", "--name", "A", "--run", "f4", "--mode", "client",
                     "--connect", router, "--router-wait", "60"], "A")
    # it says so once its first attempt failed, however long its start takes: still trying, not failed
    wait_log(procs, "A", a, "no router reachable yet")
    assert a.poll() is None
    procs.start(["router", "--listen", router], "router")
    wait_port(port)
    wait_log(procs, "A", a, "waiting for requests")  # it found the router
    procs.start(["serve", B, "--name", "B", "--run", "f4", "--mode", "client", "--connect", router], "B")
    proc = cosim("coordinate", SYSTEM, "--run", "f4", "--mode", "client", "--connect", router,
                 "--out", str(tmp_path / "out"), "--no-plots", "--stop-services")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert a.wait(10) == 0


def test_run_says_how_a_service_process_ended(tmp_path):
    """`cosim run`: a service process that exits mid-run is named with its exit code and the end of its log."""
    out = tmp_path / "out"
    proc = cosim("run", SYSTEM, "--out", str(out), "--no-plots",
                 "--set", "subsystem.A.source=../../tests/bus/slow.py:ExitingA",
                 "--set", "subsystem.A.parameters.exit_at=2.0", "--set", "subsystem.A.parameters.delay=0.0")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["subsystem"] == "A"
    assert "The service process of A (pid " in summary["message"]
    assert f"exited with code 3; its log {out / 'logs' / 'A.log'} ends with:" in summary["message"]
    assert "ExitingA: giving up at t = 2" in summary["message"]
    assert summary["message"] in proc.stdout  # the console says the same
    check_kept_rows(out, summary)
    assert summary["steps"] == 20  # the step from t = 2 was never taken
    assert "  kept 20 of 100 steps (to t = 2 s): max|g| = " in proc.stdout


def test_run_says_a_service_process_was_killed(tmp_path):
    out = tmp_path / "out"
    # --resume-wait 0: B could be brought back from its checkpoints; here the run is to fail
    proc = subprocess.Popen([*COSIM, "run", SYSTEM, "--out", str(out), "--no-plots", "--resume-wait", "0",
                             "--set", f"subsystem.A.source=../../{SLOW_A}", "--set", "run.t_end=40",
                             "--set", "subsystem.A.parameters.delay=0.01"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        started = next(line for line in proc.stdout if "started" in line)
        pid_b = int(re.search(r"B \(pid (\d+)\)", started).group(1))  # a process of the run this test started
        wait_rows(out / "results.csv", 20, proc)
        os.kill(pid_b, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, rest
    summary = json.loads((out / "summary.json").read_text())
    assert summary["subsystem"] == "B"
    assert f"The service process of B (pid {pid_b}) was killed by signal 9 (SIGKILL" in summary["message"]
    assert f"its log {out / 'logs' / 'B.log'} ends with:" in summary["message"]
    check_kept_rows(out, summary)


def test_run_says_why_a_service_process_ended_before_the_run(tmp_path):
    """A child that cannot start (here: its checkpoint folder is a file) is named with its exit code and the
    end of its log, before step 0."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "state").write_text("not a folder")
    proc = cosim("run", SYSTEM, "--out", str(out), "--no-plots", "--set", f"subsystem.A.source=../../{CKPT_A}")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    # both A and B keep checkpoints: whichever starts first is the one named
    who = re.search(r"The service process of ([AB]) \(pid ", proc.stderr)
    assert who is not None, proc.stderr
    log = out / "logs" / f"{who.group(1)}.log"
    assert f"exited with code 2 before the run started; its log {log} ends with:" in proc.stderr
    assert (f"--state-dir {out / 'state'}: cannot use it as the folder of checkpoints (File exists); give a "
            "directory this service may write") in proc.stderr
    assert not (out / "results.csv").exists()


def test_a_hung_router_is_waited_for_and_not_blamed_on_a_subsystem(procs: Processes, tmp_path):
    router, r = own_router(procs)
    start_services(procs, router, "f5")
    out = tmp_path / "out"
    co = start_coordinator(procs, router, "f5", out, "--reconnect", "20", "--set", "coordinator.zquery=exact")
    wait_rows(out / "results.csv", 30, co)
    os.kill(r.pid, signal.SIGSTOP)  # the router hangs: every query times out, every subsystem looks silent
    try:
        time.sleep(4.0)  # twice the 2 s reply deadline
    finally:
        os.kill(r.pid, signal.SIGCONT)
    assert co.wait(90) == 0, procs.log("coordinator")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 400
    assert summary["interruptions"] and summary["interruptions"][0]["cause"] == "router"
    assert "the router or the network looks hung" in procs.log("coordinator")


def test_a_router_that_stays_hung_fails_the_run_naming_the_router(procs: Processes, tmp_path):
    router, r = own_router(procs)
    start_services(procs, router, "f6")
    out = tmp_path / "out"
    co = start_coordinator(procs, router, "f6", out, "--reconnect", "3")
    wait_rows(out / "results.csv", 30, co)
    os.kill(r.pid, signal.SIGSTOP)
    try:
        assert co.wait(60) == 1
    finally:
        os.kill(r.pid, signal.SIGCONT)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["subsystem"] is None
    assert "the router or the network is hung" in summary["message"], summary["message"]
    assert "did not answer" not in summary["message"]  # no subsystem blamed
    check_kept_rows(out, summary)

"""A hung supplier is handled one way, every time: one that does not answer within its timeout is treated
exactly as one that is gone. Under `cosim run` (its process ours) a supplier that keeps checkpoints is
ended by its PID and a replacement restored, the results those of an uninterrupted run; on a bus of
services started by others the coordinator waits up to --resume-wait for a replacement, then fails naming it."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time

import numpy as np
import pytest

from cosim_bus.runtime.results import read_results

from .conftest import COSIM, ROOT, Processes, cosim
from .test_faults import SYSTEM, B, wait_rows

CKPT_A = "tests/bus/slow.py:CheckpointedSlowA"
SETTINGS = ["--set", "run.t_end=12", "--set", "subsystem.A.parameters.delay=0.01", "--set", "coordinator.zquery=exact"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> np.ndarray:
    out = tmp_path_factory.mktemp("mem")
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(out), "--no-plots", *SETTINGS,
                "--set", f"subsystem.A.source={ROOT / CKPT_A.split(':')[0]}:CheckpointedSlowA")
    assert mem.returncode == 0, mem.stderr
    return np.array(read_results(out / "results.csv")[1])


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] == "Z"  # a zombie has ended
    except FileNotFoundError:
        return True


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_under_cosim_run_a_hung_supplier_is_replaced_and_the_run_completes_unchanged(tmp_path, uninterrupted, seed):
    rows = random.Random(seed).randrange(10, 90)
    out = tmp_path / "out"
    proc = subprocess.Popen(COSIM + ["run", SYSTEM, "--out", str(out), "--no-plots", *SETTINGS, "--set",
                                     f"subsystem.A.source={ROOT / CKPT_A.split(':')[0]}:CheckpointedSlowA"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)
    pid = None
    try:
        assert proc.stdout is not None
        line = ""
        while "started A (pid" not in line:
            line = proc.stdout.readline()
            assert line, "cosim run ended before starting its services"
        pid = int(line.split("started A (pid ")[1].split(")")[0])
        wait_rows(out / "results.csv", rows, proc)
        t_hung = time.monotonic()
        os.kill(pid, signal.SIGSTOP)  # our child's child, by its pid
        rest, _ = proc.communicate(timeout=90)
        took = time.monotonic() - t_hung
    finally:
        if proc.poll() is None:
            proc.kill()
        if pid is not None and not gone(pid):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 0, rest
    assert "restarted A (pid" in rest and "A is back and restored" in rest
    assert gone(pid)  # the hung process was ended, never left behind
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and [i["cause"] for i in summary["interruptions"]] == ["subsystem A"]
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]), uninterrupted, rtol=0, atol=1e-12,
                               equal_nan=True)
    assert took < 60


@pytest.mark.parametrize("wait", [0, 3])
def test_on_a_bus_of_others_a_hung_supplier_fails_the_run_within_timeout_and_resume_wait(
        procs: Processes, router, tmp_path, wait):
    run = f"h{wait}"
    a = procs.start(["serve", CKPT_A, "--name", "A", "--run", run, "--mode", "client", "--connect", router,
                     "--state-dir", str(tmp_path / "state")], "A")
    procs.start(["serve", B, "--name", "B", "--run", run, "--mode", "client", "--connect", router], "B")
    out = tmp_path / "out"
    co = procs.start(["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router, "--out", str(out),
                      "--no-plots", "--stop-services", "--resume-wait", str(wait), *SETTINGS], "coordinator")
    wait_rows(out / "results.csv", 30, co)
    t_hung = time.monotonic()
    os.kill(a.pid, signal.SIGSTOP)
    try:
        assert co.wait(30) == 1, procs.log("coordinator")
        took = time.monotonic() - t_hung
    finally:
        os.kill(a.pid, signal.SIGCONT)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["subsystem"] == "A"
    assert took < 2.0 + wait + 4.0, took  # the reply timeout, --resume-wait, and the time to stop
    if wait:
        assert "waiting up to 3 s for a replacement" in procs.log("coordinator")
    header, rows = read_results(out / "results.csv")
    assert len(rows) == summary["steps"] + 1 and all(len(r) == len(header) for r in rows)


def test_a_second_coordinator_on_a_run_in_progress_is_refused_and_the_first_goes_on(procs: Processes, router,
                                                                                     tmp_path, uninterrupted):
    run = "two"
    procs.start(["serve", CKPT_A, "--name", "A", "--run", run, "--mode", "client", "--connect", router], "A")
    procs.start(["serve", B, "--name", "B", "--run", run, "--mode", "client", "--connect", router], "B")
    out = tmp_path / "out"
    first = procs.start(["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router, "--out",
                         str(out), "--no-plots", "--stop-services", *SETTINGS], "coordinator")
    wait_rows(out / "results.csv", 20, first)
    second = cosim("coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router, "--out",
                   str(tmp_path / "second"), "--no-plots", "--set", "subsystem.A.parameters.fct=atan")
    assert second.returncode == 2, second.stdout + second.stderr
    assert f"--run {run}: another coordinator is running run {run!r} on this bus" in second.stderr
    assert first.wait(60) == 0, procs.log("coordinator")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["config"]["subsystem"][0]["parameters"]["fct"] == "tan"
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]), uninterrupted, rtol=0, atol=1e-12,
                               equal_nan=True)


def test_a_replacement_takes_over_from_a_hung_supplier_on_a_bus_of_others(procs: Processes, router, tmp_path,
                                                                          uninterrupted):
    run = "swap"
    serve_a = ["serve", CKPT_A, "--name", "A", "--run", run, "--mode", "client", "--connect", router,
               "--state-dir", str(tmp_path / "state")]
    a = procs.start(serve_a, "A")
    procs.start(["serve", B, "--name", "B", "--run", run, "--mode", "client", "--connect", router], "B")
    out = tmp_path / "out"
    co = procs.start(["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router, "--out", str(out),
                      "--no-plots", "--stop-services", *SETTINGS], "coordinator")
    wait_rows(out / "results.csv", 30, co)
    os.kill(a.pid, signal.SIGSTOP)
    procs.start(serve_a, "A-again")  # the supplier starts a replacement
    try:
        deadline = time.monotonic() + 30
        while "A is back and restored" not in procs.log("coordinator"):
            assert co.poll() is None and time.monotonic() < deadline, procs.log("coordinator")
            time.sleep(0.05)
    finally:
        os.kill(a.pid, signal.SIGCONT)  # the old process wakes up after its replacement took over
    assert co.wait(60) == 0, procs.log("coordinator")
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]), uninterrupted, rtol=0, atol=1e-12,
                               equal_nan=True)

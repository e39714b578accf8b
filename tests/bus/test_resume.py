"""A subsystem that can save and restore its state survives a restart: the run resumes from the last
completed step, and the results are those of an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess

import numpy as np

from cosim_bus.runtime.results import read_results

from .conftest import COSIM, ROOT, Processes, cosim
from .test_faults import SYSTEM, B, wait_rows

CKPT_A = "tests/bus/slow.py:CheckpointedSlowA"
SETTINGS = ["--set", "run.t_end=30", "--set", "subsystem.A.parameters.delay=0.01", "--set", "coordinator.zquery=exact"]


def reference(tmp_path):
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots",
                "--set", "run.t_end=30", "--set", "coordinator.zquery=exact")
    assert mem.returncode == 0
    return np.array(read_results(tmp_path / "mem" / "results.csv")[1])


def test_restarted_service_resumes_the_run(procs: Processes, router, tmp_path):
    serve_a = ["serve", CKPT_A, "--name", "A", "--run", "r5", "--mode", "client", "--connect", router,
               "--state-dir", str(tmp_path / "state")]
    a = procs.start(serve_a, "A")
    procs.start(["serve", B, "--name", "B", "--run", "r5", "--mode", "client", "--connect", router], "B")
    out = tmp_path / "out"
    co = procs.start(["coordinate", SYSTEM, "--run", "r5", "--mode", "client", "--connect", router, "--out", str(out),
                      "--no-plots", "--stop-services", *SETTINGS], "coordinator")
    wait_rows(out / "results.csv", 60, co)
    os.kill(a.pid, signal.SIGKILL)
    a.wait()
    procs.start(serve_a, "A-again")  # the supplier restarts its service, same command
    assert co.wait(60) == 0, procs.log("coordinator")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 300
    assert [i["cause"] for i in summary["interruptions"]] == ["subsystem A"]
    assert "subsystem A was lost at step" in procs.log("coordinator")
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]), reference(tmp_path), rtol=0,
                               atol=1e-12, equal_nan=True)
    assert list((tmp_path / "state").glob("A.r5.*.ckpt"))  # the checkpoints stayed with the supplier


def kill_a_mid_run(out, args: list[str], rows: int) -> tuple[int, str]:
    """``cosim run SYSTEM --out OUT ARGS`` with the checkpointed A; A's process is killed (by its PID, a child
    this test's command started) once ``rows`` rows are written. Returns the command's exit code and output."""
    proc = subprocess.Popen(COSIM + ["run", SYSTEM, "--out", str(out), "--no-plots", *args,
                                     "--set", f"subsystem.A.source={ROOT / CKPT_A.split(':')[0]}:CheckpointedSlowA"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        line = ""
        while "started A (pid" not in line:
            line = proc.stdout.readline()
            assert line, "cosim run ended before starting its services"
        pid = int(line.split("started A (pid ")[1].split(")")[0])
        wait_rows(out / "results.csv", rows, proc)
        os.kill(pid, signal.SIGKILL)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, rest


def test_cosim_run_restarts_its_own_child_and_resumes(tmp_path):
    out = tmp_path / "out"
    code, rest = kill_a_mid_run(out, SETTINGS, 60)
    assert code == 0, rest
    assert "restarted A (pid" in rest and "is back and restored" in rest
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and [i["cause"] for i in summary["interruptions"]] == ["subsystem A"]
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]), reference(tmp_path), rtol=0,
                               atol=1e-12, equal_nan=True)


def test_an_iterated_run_resumes_after_a_kill_mid_pass_as_if_uninterrupted(tmp_path):
    # coupling = iterate repeats steps from the services' in-memory checkpoints (and starts up over parts of
    # the first step); a service killed while a step is being repeated comes back from its last checkpoint
    # on disk, the step is sent again from its first pass, and the results are those of an uninterrupted run
    iterate = ["--set", "run.t_end=12", "--set", "subsystem.A.parameters.delay=0.01", "--set",
               "coordinator.zquery=exact", "--set", "coordinator.coupling=iterate", "--set",
               "coordinator.coupling_order=2", "--set", "subsystem.A.parameters.integrator=rk4", "--set",
               "subsystem.B.parameters.integrator=rk4"]
    out = tmp_path / "out"
    code, rest = kill_a_mid_run(out, iterate, 40)
    assert code == 0, rest
    assert "is back and restored" in rest
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots", *iterate,
                "--set", f"subsystem.A.source={ROOT / CKPT_A.split(':')[0]}:CheckpointedSlowA")
    assert mem.returncode == 0, mem.stderr
    bus, alone = (json.loads((d / "summary.json").read_text()) for d in (out, tmp_path / "mem"))
    assert bus["status"] == "completed" and [i["cause"] for i in bus["interruptions"]] == ["subsystem A"]
    assert bus["coupling_startup_passes"] == alone["coupling_startup_passes"] > 0
    np.testing.assert_allclose(np.array(read_results(out / "results.csv")[1]),
                               np.array(read_results(tmp_path / "mem" / "results.csv")[1]), rtol=0, atol=1e-12,
                               equal_nan=True)


def test_a_run_under_error_control_resumes_after_a_kill_as_if_uninterrupted(tmp_path):
    # step doubling redoes steps from the services' in-memory checkpoints; a service killed in the middle comes
    # back from its last checkpoint on disk, and the run takes the same steps, redone ones included
    adaptive = ["--set", "run.t_end=6", "--set", "subsystem.A.parameters.delay=0.005", "--set",
                "coordinator.zquery=exact", "--set", "coordinator.coupling=extrapolate", "--set",
                "subsystem.A.parameters.integrator=rk4", "--set", "subsystem.B.parameters.integrator=rk4",
                "--set", "run.rtol=1e-3", "--set", "run.atol=1e-3"]
    out = tmp_path / "out"
    code, rest = kill_a_mid_run(out, adaptive, 40)
    assert code == 0, rest
    assert "is back and restored" in rest
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots", *adaptive,
                "--set", f"subsystem.A.source={ROOT / CKPT_A.split(':')[0]}:CheckpointedSlowA")
    assert mem.returncode == 0, mem.stderr
    bus, alone = (json.loads((d / "summary.json").read_text()) for d in (out, tmp_path / "mem"))
    assert bus["status"] == "completed" and [i["cause"] for i in bus["interruptions"]] == ["subsystem A"]
    assert bus["steps"] == alone["steps"] and bus["steps_rejected"] == alone["steps_rejected"]
    assert (out / "results.csv").read_text() == (tmp_path / "mem" / "results.csv").read_text()

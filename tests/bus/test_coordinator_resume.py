"""A coordinator that dies can be resumed: `cosim run SYSTEM --out DIR --resume` after a `kill -9` of the first
`cosim run` starts the services again on the same run, restores each to the step of the coordinator's last
checkpoint from its own, and goes on to the results of an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

from .conftest import COSIM, ROOT, Processes, cosim
from .test_faults import SYSTEM, rows_in

CKPT_A = f"{ROOT / 'tests' / 'bus' / 'slow.py'}:CheckpointedSlowA"
SETTINGS = ["--set", "run.t_end=20", "--set", "subsystem.A.parameters.delay=0.01",
            "--set", f"subsystem.A.source={CKPT_A}", "--no-plots"]


def kill_mid_run(out, rows: int) -> int:
    """``cosim run`` into ``out``, killed with SIGKILL (by its PID, our child) once ``rows`` rows are written;
    its services end with it. Returns the rows it left."""
    proc = subprocess.Popen(COSIM + ["run", SYSTEM, "--out", str(out), *SETTINGS], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while rows_in(out / "results.csv") < rows:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    return rows_in(out / "results.csv")


def test_a_killed_coordinator_resumes_to_the_results_of_an_uninterrupted_run(tmp_path):
    whole = cosim("run", SYSTEM, "--out", str(tmp_path / "whole"), *SETTINGS)
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "out"
    left = kill_mid_run(out, 60)
    assert 60 <= left < 200 and json.loads((out / "summary.json").read_text())["status"] == "running"
    again = cosim("run", SYSTEM, "--out", str(out), "--resume", *SETTINGS)
    assert again.returncode == 0, again.stdout + again.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 200
    assert "resumed after step" in summary["message"]
    assert (out / "results.csv").read_text() == (tmp_path / "whole" / "results.csv").read_text()
    assert not (out / "state").exists()  # a run that ends removes its checkpoints, the coordinator's too


def test_resuming_a_folder_without_a_checkpoint_or_with_another_system_is_refused(tmp_path):
    done = tmp_path / "done"
    assert cosim("run", SYSTEM, "--out", str(done), *SETTINGS).returncode == 0
    proc = cosim("run", SYSTEM, "--out", str(done), "--resume", *SETTINGS)
    assert proc.returncode == 2 and "--resume: " in proc.stderr and "holds no coordinator checkpoint" in proc.stderr
    out = tmp_path / "out"
    kill_mid_run(out, 40)
    other = cosim("run", SYSTEM, "--out", str(out), "--resume", *SETTINGS, "--set", "coordinator.lambda=0.4")
    assert other.returncode == 2, other.stdout + other.stderr
    assert "--resume: the system differs from the run in" in other.stderr and "coordinator.lambda" in other.stderr


def test_cosim_coordinate_resumes_against_the_services_still_on_the_bus(procs: Processes, router, tmp_path):
    run = "cr"
    procs.start(["serve", CKPT_A, "--name", "A", "--run", run, "--mode", "client", "--connect", router,
                 "--state-dir", str(tmp_path / "sa")], "A")
    procs.start(["serve", "services/paper_b.py:SubsystemB", "--name", "B", "--run", run, "--mode", "client",
                 "--connect", router, "--state-dir", str(tmp_path / "sb")], "B")
    out = tmp_path / "out"
    args = ["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router, "--out", str(out), *SETTINGS]
    first = procs.start(args, "coordinator")
    deadline = time.monotonic() + 60
    while rows_in(out / "results.csv") < 60:
        assert first.poll() is None and time.monotonic() < deadline
        time.sleep(0.02)
    os.kill(first.pid, signal.SIGKILL)  # our child, by its pid
    first.wait(30)
    again = cosim(*args, "--resume", "--stop-services", "--wait", "30")
    assert again.returncode == 0, again.stdout + again.stderr
    assert "resumed after step" in json.loads((out / "summary.json").read_text())["message"]
    mem = cosim("run", SYSTEM, "--transport", "memory", "--out", str(tmp_path / "mem"), *SETTINGS)
    assert mem.returncode == 0, mem.stderr
    assert (out / "results.csv").read_text() == (tmp_path / "mem" / "results.csv").read_text()
    assert not (out / "state").exists()

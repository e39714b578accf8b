"""A results folder has one writer, and what is in it is whole and says whose it is: two runs on one folder,
a folder that is a file or cannot be made, a disk that fills up mid-run, a run killed with SIGKILL."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import time

import pytest

from cosim_bus.config import load_system
from cosim_bus.errors import ResultsError
from cosim_bus.runtime import results
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import LOCK_FILE, read_results, write_summary

from .conftest import COSIM, ROOT, cosim
from .test_faults import SLOW_A, SYSTEM, rows_in, wait_rows

SLOW = ["--set", f"subsystem.A.source={ROOT / SLOW_A.split(':')[0]}:SlowA",
        "--set", "subsystem.A.parameters.delay=0.01", "--set", "run.t_end=40", "--no-plots"]


def start_slow(out, *extra: str, cwd=ROOT) -> subprocess.Popen:
    return subprocess.Popen(COSIM + ["run", str(ROOT / SYSTEM), *SLOW, *(["--out", str(out)] if out else []), *extra],
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    return out


def test_a_second_run_on_a_folder_in_use_is_refused_before_it_starts_anything(tmp_path):
    out = tmp_path / "out"
    first = start_slow(out)
    try:
        wait_rows(out / "results.csv", 20, first)
        second = cosim("run", SYSTEM, "--out", str(out), "--no-plots")
        assert second.returncode == 2, second.stdout + second.stderr
        assert f"--out {out}: another run is writing there (pid {first.pid} on " in second.stderr
        assert "started" not in second.stdout and "router on" not in second.stdout  # no process was started
        assert first.poll() is None  # the first goes on, its rows its own
    finally:
        stop(first)
    header, rows = read_results(out / "results.csv")
    assert all(len(r) == len(header) for r in rows) and [r[0] for r in rows] == sorted(r[0] for r in rows)


def test_without_out_a_second_run_writes_beside_the_first_and_says_where(tmp_path):
    first = start_slow(None, cwd=tmp_path)
    try:
        wait_rows(tmp_path / "runs" / "fig6a" / "results.csv", 20, first)
        second = subprocess.run(COSIM + ["run", str(ROOT / SYSTEM), "--no-plots", "--transport", "memory"],
                                cwd=tmp_path, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
        assert second.returncode == 0, second.stdout + second.stderr
        assert second.stdout.startswith("runs/fig6a/ is being written by another run: this run writes to "
                                        "runs/fig6a-2/\n")
        assert "results in runs/fig6a-2/" in second.stdout
        assert json.loads((tmp_path / "runs" / "fig6a-2" / "summary.json").read_text())["steps"] == 100
    finally:
        stop(first)


@pytest.mark.parametrize("where, reason", [("file", "is a file, not a folder"),
                                           ("file/sub", "cannot be written (Not a directory)")])
def test_an_out_that_cannot_be_a_folder_is_a_configuration_error(tmp_path, where, reason):
    (tmp_path / "file").write_text("not a folder\n")
    proc = cosim("run", SYSTEM, "--out", str(tmp_path / where), "--no-plots")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"--out {tmp_path / where}: {reason}" in proc.stderr


def test_a_disk_that_fills_up_ends_the_run_with_every_row_whole(tmp_path, monkeypatch):
    real, budget = os.write, [40]

    def filling(fd: int, data: bytes) -> int:  # the 41st row does not fit: half of it is written, then ENOSPC
        if os.path.basename(os.readlink(f"/proc/self/fd/{fd}")) == "results.csv":
            budget[0] -= 1
            if budget[0] < 0:
                real(fd, data[: len(data) // 2])
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(results.os, "write", filling)
    summary = run_memory(load_system(ROOT / SYSTEM), tmp_path)
    assert summary.status == "failed" and summary.steps == 38  # the header and rows t = 0 .. 3.8
    assert f"cannot write row 39 (t = 3.9 s) to {tmp_path / 'results.csv'}: No space left on device; the 39 rows " \
           "before it are kept" in summary.message
    header, rows = read_results(tmp_path / "results.csv")
    assert len(rows) == 39 and all(len(r) == len(header) for r in rows)
    assert (tmp_path / "results.csv").read_bytes().endswith(b"\n")  # no torn row
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "failed"


def test_a_summary_that_cannot_be_written_leaves_no_temporary_file(tmp_path):
    summary = run_memory(load_system(ROOT / SYSTEM, ["run.t_end=1.0"]), tmp_path / "ok")
    gone = tmp_path / "gone"
    with pytest.raises(ResultsError, match=f"cannot write {gone / 'summary.json'}: No such file or directory"):
        write_summary(gone / "summary.json", summary)
    assert not gone.exists()
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro" / "summary.json.tmp").mkdir()  # a name that cannot be a file
    with pytest.raises(ResultsError):
        write_summary(tmp_path / "ro" / "summary.json", summary)


def test_a_run_killed_by_sigkill_leaves_a_summary_that_says_it_was_running(tmp_path):
    out = tmp_path / "out"
    assert cosim("run", SYSTEM, "--out", str(out), "--no-plots", "--transport", "memory").returncode == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"  # an earlier run's
    proc = start_slow(out)
    try:
        deadline = time.monotonic() + 60
        while not (json.loads((out / "summary.json").read_text())["status"] == "running"
                   and 20 <= rows_in(out / "results.csv") <= 100):  # this run's rows, not the earlier run's 100
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)  # our child, by its pid
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    left = json.loads((out / "summary.json").read_text())
    assert left["status"] == "running" and f"(pid {proc.pid})" in left["message"]
    assert (out / LOCK_FILE).is_file()
    again = cosim("run", SYSTEM, "--out", str(out), "--no-plots", "--transport", "memory")  # no stale lock
    assert again.returncode == 0, again.stderr

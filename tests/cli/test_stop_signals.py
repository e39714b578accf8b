"""SIGTERM and SIGHUP in this process: the first raises Stopped (a KeyboardInterrupt, so the coordinator
keeps the steps and writes the summary), later ones are only noted, a held section defers it, an ignored
SIGHUP (nohup) stays ignored; the summary names the signal. And ``cosim run --transport memory`` on SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim_bus.runtime import launch
from cosim_bus.runtime.launch import Where
from cosim_bus.runtime.results import ResultsWriter
from cosim_bus.runtime.signals import Stopped, StopSignals

from ..conftest import PAPER, paper_system

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGHUP"), reason="POSIX signals")
ROOT = Path(__file__).resolve().parents[2]


def deliver(sig: int) -> None:
    os.kill(os.getpid(), sig)
    for _ in range(100):  # the handler runs between bytecodes of the main thread
        time.sleep(0.001)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_first_signal_raises_stopped_later_ones_are_noted(sig):
    before = signal.getsignal(sig)
    with StopSignals() as signals:
        with pytest.raises(Stopped) as caught:
            deliver(sig)
        assert isinstance(caught.value, KeyboardInterrupt)
        assert str(caught.value) == f"stopped by {signal.Signals(sig).name}"
        deliver(signal.SIGTERM)  # the clean-up goes on
        assert signals.received == signal.Signals(sig).name
        assert signals.exit_code == 128 + sig
    assert signal.getsignal(sig) == before


def test_a_held_section_is_not_interrupted():
    with StopSignals() as signals:
        done = False
        with pytest.raises(Stopped), StopSignals.held():
            deliver(signal.SIGTERM)
            done = True
        assert done and signals.received == "SIGTERM"


def test_an_ignored_sighup_stays_ignored():
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with StopSignals() as signals:
            deliver(signal.SIGHUP)
            assert signals.received is None
    finally:
        signal.signal(signal.SIGHUP, before)


def test_summaries_name_the_signal(tmp_path):
    from cosim_bus.runtime.local import memory_coordinator

    system = paper_system("fig6a")
    co = memory_coordinator(system)
    co.handshake()
    out = tmp_path / "out"
    summary = co.run(out)
    interrupted = type(summary)(**{**summary.__dict__, "status": "failed",
                                   "message": "interrupted at step 7 (t = 0.7 s); results up to there are kept"})
    signals = StopSignals()
    assert signals.note(interrupted, out) is interrupted  # no signal: as it was
    signals.signum = signal.SIGTERM
    noted = signals.note(interrupted, out)
    assert noted.message == "stopped by SIGTERM at step 7 (t = 0.7 s); results up to there are kept"
    assert json.loads((out / "summary.json").read_text())["message"] == noted.message
    assert signals.note(summary, out) is summary  # it had completed

    # outside the loop: the run's own summary if it wrote one, else a new one
    stopped = Stopped(signal.SIGTERM)
    kept = launch._stopped_outside_the_loop(stopped, [co, None], system, out, Where("memory"), time.perf_counter())
    assert kept is co.summary and kept.run_id == co.run_id
    fresh = tmp_path / "fresh"
    made = launch._stopped_outside_the_loop(stopped, [], system, fresh, Where("embedded"), time.perf_counter())
    assert made.status == "failed" and made.steps == 0 and made.transport == "zenoh"
    assert made.message == "stopped by SIGTERM before step 0 (before the handshake was done); nothing was computed"
    assert json.loads((fresh / "summary.json").read_text())["message"] == made.message
    # after the handshake, with rows of this run written (the loop had ended)
    other = memory_coordinator(system)
    before = launch._mtime(fresh / "results.csv")
    writer = ResultsWriter(fresh / "results.csv", ["t", "z"])
    for k in range(4):
        writer.write([0.1 * k, 0.0])
    writer.close()
    late = launch._stopped_outside_the_loop(stopped, [other, before], system, fresh, Where("memory"),
                                            time.perf_counter())
    assert late.steps == 3 and late.message.startswith("stopped by SIGTERM at step 3 (t = 0.3 s)")


def test_a_row_handed_to_the_file_as_a_signal_lands_is_counted(tmp_path, monkeypatch):
    # the stop signal is raised between two statements: here after the row reached the file, before the
    # writer counted it; the summary's step count comes from the rows the file holds
    from cosim_bus.runtime import results
    from cosim_bus.runtime.results import read_results

    writer = ResultsWriter(tmp_path / "results.csv", ["t", "z"])
    writer.write([0.0, 0.0])
    real = os.write

    def signal_after_write(fd: int, data: bytes) -> int:
        real(fd, data)
        raise Stopped(signal.SIGTERM)

    monkeypatch.setattr(results.os, "write", signal_after_write)
    with pytest.raises(Stopped):
        writer.write([0.1, 1.0])
    monkeypatch.setattr(results.os, "write", real)
    assert writer.rows == 1
    writer.close()
    assert writer.rows == 2 == len(read_results(tmp_path / "results.csv")[1])


def test_sigterm_stops_a_memory_run(tmp_path):
    out = tmp_path / "out"
    run = subprocess.Popen([sys.executable, "-m", "cosim_bus.cli", "run", str(PAPER / "fig6a.toml"), "--transport",
                            "memory", "--set", "run.t_end=1000000", "--out", str(out), "--no-plots"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (out / "results.csv").is_file() or (out / "results.csv").stat().st_size < 10_000:
            assert run.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        run.send_signal(signal.SIGTERM)
        output = run.communicate(timeout=15)[0].decode()
        assert run.returncode == 128 + signal.SIGTERM, output
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "failed" and summary["steps"] > 0
        assert summary["message"].startswith(f"stopped by SIGTERM at step {summary['steps']} ")
        assert f"failed: {summary['message']}" in output
    finally:
        if run.poll() is None:
            run.kill()
        run.wait()

"""Error control through the real CLI and bus: the same steps, redone steps and results over Zenoh (one process
per subsystem, each redoing steps from its own checkpoints) as in memory, to the byte; the preamble and the
closing lines say what error control did."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COUPLING = ROOT / "examples" / "paper" / "coupling.toml"
SETTINGS = ["--set", "coordinator.coupling=extrapolate", "--set", "coordinator.coupling_order=1",
            "--set", "run.rtol=1e-3", "--set", "run.atol=1e-3", "--set", "run.t_end=3.0"]


def cosim_run(out: Path, transport: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(COUPLING), "--no-plots", "--transport",
                           transport, *SETTINGS, "--out", str(out)], capture_output=True, text=True, timeout=180,
                          stdin=subprocess.DEVNULL)


def test_zenoh_and_memory_take_the_same_steps_to_the_byte(tmp_path):
    memory, zenoh = cosim_run(tmp_path / "m", "memory"), cosim_run(tmp_path / "z", "zenoh")
    assert memory.returncode == 0 and zenoh.returncode == 0, memory.stderr + zenoh.stderr
    assert (tmp_path / "m" / "results.csv").read_bytes() == (tmp_path / "z" / "results.csv").read_bytes()
    lines = memory.stdout.splitlines()
    assert any(line.startswith("  error control to t = 3 s (rtol = 0.001, atol = 0.001; step doubling, steps of "
                               "1e-11 to 0.25 s, the first 0.1 s)") for line in lines), memory.stdout
    closing = [line for line in lines if line.startswith("  error control: ")]
    assert len(closing) == 1 and "redone shorter; estimated error of the outputs and boundary variables" in closing[0]
    assert closing == [line for line in zenoh.stdout.splitlines() if line.startswith("  error control: ")]


def test_the_defect_and_the_output_times_over_zenoh_are_those_in_memory_to_the_byte(tmp_path):
    extra = ["--set", "run.estimator=defect", "--set", "run.output_interval=0.25"]
    runs = [subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(COUPLING), "--no-plots", "--transport",
                            transport, *SETTINGS, *extra, "--out", str(tmp_path / transport)], capture_output=True,
                           text=True, timeout=180, stdin=subprocess.DEVNULL) for transport in ("memory", "zenoh")]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    memory, zenoh = ((tmp_path / t / "results.csv").read_text() for t in ("memory", "zenoh"))
    assert memory == zenoh
    assert [line.split(",")[0] for line in memory.splitlines()[1:]] == [repr(i * 0.25) for i in range(13)]
    assert "the defect estimate" in runs[1].stdout and "a row every 0.25 s" in runs[1].stdout

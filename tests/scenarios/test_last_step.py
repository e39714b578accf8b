"""t_end need not be a multiple of dt: the last step is shorter and lands on t_end (an FMU's stop time of
4 pi, say). The steps before it are those of the longer run, bit for bit; the coupling forms' polynomials
span the shorter step; the summary counts the steps and gives their lengths."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from cosim_bus.config import load_system
from cosim_bus.runtime.local import run_memory

ROOT = Path(__file__).resolve().parents[2]
COUPLING = ROOT / "examples" / "paper" / "coupling.toml"


def rows(out: Path) -> list[list[str]]:
    with (out / "results.csv").open() as f:
        return list(csv.reader(f))[1:]


def run(tmp_path: Path, name: str, *overrides: str) -> tuple[list[list[str]], dict]:
    out = tmp_path / name
    run_memory(load_system(COUPLING, overrides), out)
    return rows(out), json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("form, order", [("hold", 1), ("extrapolate", 2), ("iterate", 3)])
def test_the_last_step_lands_on_t_end(tmp_path, form, order):
    forms = (f"coordinator.coupling={form}", f"coordinator.coupling_order={order}")
    short, summary = run(tmp_path, "short", "run.t_end=0.95", *forms)
    whole, _ = run(tmp_path, "whole", "run.t_end=1.0", *forms)
    assert [r[0] for r in short] == [r[0] for r in whole[:10]] + ["0.95"]
    assert short[:10] == whole[:10]  # the full steps are those of the longer run, to the bit
    assert summary["status"] == "completed" and summary["steps"] == summary["steps_planned"] == 10
    assert summary["t_reached"] == 0.95 and summary["steps_accepted"] == 10 and summary["steps_rejected"] == 0
    assert summary["dt_smallest"] == pytest.approx(0.05, rel=1e-12)
    assert summary["dt_largest"] == summary["dt_median"] == 0.1


@pytest.mark.parametrize("form, order", [("extrapolate", 2), ("iterate", 3)])
def test_the_short_step_is_as_accurate_as_the_scheme(tmp_path, form, order):
    # RK4 in both subsystems: against a run 20 times finer, the short last step keeps the scheme's accuracy,
    # where a whole step of dt taken and called t = 0.95 would be 1e-2 off
    forms = (f"coordinator.coupling={form}", f"coordinator.coupling_order={order}")
    short, _ = run(tmp_path, "short", "run.t_end=0.95", *forms)
    fine, _ = run(tmp_path, "fine", "run.t_end=0.95", "run.dt=0.005", *forms)
    whole, _ = run(tmp_path, "whole", "run.t_end=1.0", *forms)
    z_short, z_fine, z_whole = (float(r[-1][1]) for r in (short, fine, whole))
    assert abs(z_short - z_fine) < 1e-4 < abs(z_whole - z_fine)


def test_four_pi_is_a_stop_time(tmp_path):
    system = load_system(COUPLING, [f"run.t_end={4 * math.pi!r}"])
    assert system.settings.run.steps == 126 and not system.settings.run.whole
    summary = run_memory(system, tmp_path / "out")
    assert summary.status == "completed" and summary.t_reached == 4 * math.pi
    assert float(rows(tmp_path / "out")[-1][0]) == 4 * math.pi


def test_a_t_end_within_round_off_of_a_multiple_is_that_multiple():
    settings = load_system(COUPLING, ["run.t_end=0.30000000000000004", "run.dt=0.1"]).settings
    assert settings.run.steps == 3 and settings.run.whole and settings.run.step_length(2) == 0.1


def test_cosim_run_says_the_last_step_is_shorter(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(COUPLING), "--transport", "memory",
                           "--no-plots", "--set", "run.t_end=0.95", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert ("  the last step is 0.05 s long: it lands on t_end = 0.95 s, which is not a multiple of dt = 0.1 s"
            in proc.stdout.splitlines())

"""The paper's numerical example (Gu & Asada 2004, Sec. 6.1): every case file of examples/paper/.

Each test asserts the outcome cosim-bus observes for that case (examples/paper/README.md has the
numbers), with bounds of about a decade on the error levels and tight bounds on the final z, so that a
change of the control law, of the sliding variable or of the subsystems shows up.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT, paper_system

PNGS = ("z.png", "s.png", "g.png", "outputs.png")
HEADER = ["t", "z.z", "s.g", "g.g", "A.y", "B.y", "remnant"]


def _run(case: str, out: Path, *overrides: str):
    """Run a case in memory; return its summary and its results as a dict of columns."""
    summary = run_memory(paper_system(case, *overrides), out)
    header, rows = read_results(out / "results.csv")
    assert header == HEADER
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return summary, {h: data[:, i] for i, h in enumerate(header)}


def _completed(summary, cols) -> None:
    assert summary.status == "completed", summary.message
    assert summary.steps == 100 and len(cols["t"]) == 101
    assert summary.index == {"g": 3}


# -- Fig. 6: fct = tan, z0 = 1 ------------------------------------------------------------------------
def test_fig6a_converges_with_lambda_half(tmp_path):
    summary, cols = _run("fig6a", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-5 < summary.late_max_abs_g < 1e-4
    assert 1e-5 < summary.late_max_abs_s < 1e-4  # n = 1: s is not driven to round-off
    assert 0.5 < summary.max_abs_s < 1.5
    assert summary.final_z["z"] == pytest.approx(-0.088331, abs=1e-5)
    # the z updates never saturate (|dz| < eps0 = 1), and g stays within 1e-2 from t = 2.4 s on
    assert np.max(np.abs(np.diff(cols["z.z"]))) < 1.0
    assert np.all(np.abs(cols["g.g"][cols["t"] >= 2.5]) < 1e-2)


def test_fig6b_small_lambda_single_rate_does_not_converge(tmp_path):
    summary, cols = _run("fig6b", tmp_path)
    _completed(summary, cols)  # bounded (|s| far below s_limit) but not converging
    assert not summary.converged
    assert 5.0 < summary.late_max_abs_s < 15.0
    assert 5.0 < summary.late_max_abs_g < 15.0
    # bang-bang: z moves by exactly eps0 = 1 in most steps, over several branches of tan
    dz = np.abs(np.diff(cols["z.z"]))
    assert np.mean(np.isclose(dz, 1.0, atol=1e-12)) > 0.8
    assert np.ptp(cols["z.z"]) > 2 * np.pi
    # Eq. 50 is violated: the remnant |J^-1 R| exceeds eps0 on the second half too
    late = cols["t"][1:] >= 5.0
    assert np.max(cols["remnant"][1:][late]) > 1.0


def test_fig6c_multirate_fixes_small_lambda(tmp_path):
    summary, cols = _run("fig6c", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert summary.late_max_abs_g < 1e-12  # round-off: lambda = dt makes the discrete g dynamics deadbeat
    assert summary.late_max_abs_s < 1e-12
    assert 0.01 < summary.max_abs_s < 0.1
    assert summary.final_z["z"] == pytest.approx(-0.091465, abs=1e-5)
    assert np.all(np.abs(cols["g.g"][cols["t"] >= 0.5]) < 1e-2)


# -- Fig. 9: fct = atan, z0 = 10 ----------------------------------------------------------------------
def test_fig9a_large_eps0_single_rate_converges_here(tmp_path):
    # The paper reports divergence for this case; under docs/algorithm.md's reconstruction it converges.
    summary, cols = _run("fig9a", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-4 < summary.late_max_abs_g < 1e-3
    assert 1e-5 < summary.late_max_abs_s < 1e-4
    assert 1.0 < summary.max_abs_s < 10.0
    assert summary.final_z["z"] == pytest.approx(-0.080274, abs=1e-5)


def test_fig9b_multirate_converges(tmp_path):
    summary, cols = _run("fig9b", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-4 < summary.late_max_abs_g < 1e-3  # the start-up transient on s = 0, decaying like e^(-t/lambda)
    assert summary.late_max_abs_s < 1e-12  # n = 20 Newton iterations put s at round-off
    assert 1.0 < summary.max_abs_s < 10.0
    assert summary.final_z["z"] == pytest.approx(-0.077286, abs=1e-5)


# -- Fig. 12: fct = atan, z0 = 10, different n and eps0 ----------------------------------------------
@pytest.mark.parametrize("case", ["fig12a", "fig12a_n10"])  # n eps0 = 10 as 20 x 0.5 and as 10 x 1
def test_fig12a_n_eps0_10_converges(case, tmp_path):
    summary, cols = _run(case, tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-4 < summary.late_max_abs_g < 1e-3
    assert summary.late_max_abs_s < 1e-12
    assert summary.final_z["z"] == pytest.approx(-0.077393, abs=1e-5)
    # the first step moves z by the whole n eps0 = 10 (every iteration saturated)
    assert cols["z.z"][1] == pytest.approx(0.0, abs=1e-12)


def test_fig12b_n_eps0_3_converges_here(tmp_path):
    # The paper reports divergence for n eps0 = 3; here it converges, later than with n eps0 = 10.
    summary, cols = _run("fig12b", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-4 < summary.late_max_abs_g < 1e-3
    assert summary.late_max_abs_s < 1e-12
    assert summary.final_z["z"] == pytest.approx(-0.075467, abs=1e-5)
    assert cols["z.z"][1] == pytest.approx(7.0, abs=1e-12)  # saturated: 10 - 3
    assert np.max(np.abs(cols["g.g"][cols["t"] >= 3.0])) > 1e-2  # still settling at t = 3 s


def test_fig12b_n3_converges_here(tmp_path):
    summary, cols = _run("fig12b_n3", tmp_path)
    _completed(summary, cols)
    assert summary.converged
    assert 1e-4 < summary.late_max_abs_g < 1e-3
    assert summary.late_max_abs_s < 1e-12
    assert summary.final_z["z"] == pytest.approx(-0.075466, abs=1e-5)
    assert cols["z.z"][1] == pytest.approx(7.0, abs=1e-12)


def test_fig12_outcome_depends_on_n_times_eps0(tmp_path):
    """Cases with the same n eps0 end alike; n eps0 = 3 needs longer than n eps0 = 10."""
    runs = {c: _run(c, tmp_path / c) for c in ("fig12a", "fig12a_n10", "fig12b", "fig12b_n3")}
    z = {c: cols["z.z"] for c, (_, cols) in runs.items()}
    assert np.max(np.abs(z["fig12a"] - z["fig12a_n10"])) < 1e-9
    assert np.max(np.abs(z["fig12b"][20:] - z["fig12b_n3"][20:])) < 1e-4
    assert np.max(np.abs(z["fig12a"] - z["fig12b"])) > 1.0
    g10, g3 = runs["fig12a"][1]["g.g"], runs["fig12b"][1]["g.g"]
    assert np.max(np.abs(g3)) > 2 * np.max(np.abs(g10))


# -- the command line ---------------------------------------------------------------------------------
def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def _assert_pngs(run_dir: Path) -> None:
    for name in PNGS:
        data = (run_dir / name).read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n", name


def test_cli_run_fig6a(tmp_path):
    out = tmp_path / "fig6a"
    proc = _cli("run", "examples/paper/fig6a.toml", "--transport", "memory", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("cosim run examples/paper/fig6a.toml  (transport: memory, run ")
    assert "  subsystem A: ../../services/paper_a.py:SubsystemA; outputs y (q=2)" in lines
    assert "  subsystem B: ../../services/paper_b.py:SubsystemB; outputs y (q=2)" in lines
    assert "  boundary z; constraints g (index 3)" in lines
    assert any(re.fullmatch(r"  100 steps of dt = 0\.1 s to t = 10 s; lambda = 0\.5, n = 1, eps0 = 1, "
                            r"z-query \w+", ln) for ln in lines)
    assert any(re.fullmatch(r"completed: 100 steps in \S+ s \(\S+ steps/s\), [\d.]+ round trips per step", ln)
               for ln in lines)
    assert ("  converged (tol 0.01): late max|g| = 4.25e-05, late max|s| = 5.65e-05, max|s| = 0.889; "
            "final z = -0.088331") in lines
    assert lines[-1] == f"  results in {out}/: results.csv, summary.json, z.png, s.png, g.png, outputs.png"

    header, rows = read_results(out / "results.csv")
    assert header == HEADER and len(rows) == 101
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["converged"] is True
    assert summary["steps"] == 100 and summary["transport"] == "memory"
    assert 1e-5 < summary["late_max_abs_g"] < 1e-4
    assert summary["final_z"]["z"] == pytest.approx(-0.088331, abs=1e-5)
    assert summary["config"]["coordinator"]["lambda"] == 0.5
    _assert_pngs(out)


def test_cli_run_fig6b_completes_without_converging(tmp_path):
    out = tmp_path / "fig6b"
    proc = _cli("run", "examples/paper/fig6b.toml", "--transport", "memory", "--out", str(out), "--no-plots",
                "-q")
    assert proc.returncode == 0, proc.stderr  # completed (not diverged): exit code 0
    assert "  did not converge (tol 0.01): late max|g| = " in proc.stdout
    assert proc.stdout.splitlines()[-1] == f"  results in {out}/: results.csv, summary.json"
    assert not any((out / name).exists() for name in PNGS)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["converged"] is False
    assert 5.0 < summary["late_max_abs_s"] < 15.0


def test_cli_plot_redraws(tmp_path):
    out = tmp_path / "fig6c"
    run_memory(paper_system("fig6c"), out)
    assert not any((out / name).exists() for name in PNGS)
    proc = _cli("plot", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [str(out / name) for name in PNGS]
    _assert_pngs(out)
    # redrawing overwrites in place
    before = {name: (out / name).stat().st_mtime_ns for name in PNGS}
    assert _cli("plot", str(out)).returncode == 0
    assert all((out / name).stat().st_mtime_ns >= before[name] for name in PNGS)


def test_cli_plot_without_results_is_a_usage_error(tmp_path):
    proc = _cli("plot", str(tmp_path))
    assert proc.returncode == 2
    assert "holds no results.csv" in proc.stderr

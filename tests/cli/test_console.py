"""What ``cosim`` prints and where it writes: singular and plural counts per step, the options each
subcommand offers and the defaults its help gives, the default output directory, and an earlier run's
plots and logs removed when a new run starts in the same directory."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from cosim_bus import cli
from cosim_bus.cli import build_parser
from cosim_bus.plotting import PLOT_FILES
from cosim_bus.runtime.launch import clear_earlier_run

ROOT = Path(__file__).resolve().parents[2]
FIG6A = ROOT / "examples" / "paper" / "fig6a.toml"


def cosim(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)


def help_text(*command: str) -> str:
    """The help of a subcommand, its lines joined (argparse wraps them to the terminal's width)."""
    proc = cosim(*command, "--help")
    assert proc.returncode == 0, proc.stderr
    return " ".join(proc.stdout.split())


# -- counts per step ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("value", "text"), [(1.0, "1 round trip"), (1.0004, "1 round trip"),
                                             (1.06, "1.06 round trips"), (2.0, "2 round trips"),
                                             (0.0, "0 round trips"), (float("nan"), "n/a round trips")])
def test_a_count_per_step_is_singular_when_it_prints_as_one(value, text):
    assert cli._per_step(value, "round trip", "round trips") == text


def test_the_coupling_line_says_one_pass():
    summary = SimpleNamespace(coupling="extrapolate", coupling_order=1, coupling_passes_per_step=1.0,
                              coupling_max_defect=0.25, coupling_unconverged_steps=0,
                              coupling_startup_passes=0)
    assert cli._coupling_line(summary).startswith("coupling extrapolate (order 1): 1 pass per step (")
    summary.coupling_passes_per_step = 3.17
    assert cli._coupling_line(summary).startswith("coupling extrapolate (order 1): 3.17 passes per step (")


def test_runs_print_one_round_trip_and_one_pass_per_step(tmp_path):
    held = cosim("run", "examples/paper/fig6a.toml", "--transport", "memory", "--no-plots", "--out",
                 str(tmp_path / "held"), "--set", "run.t_end=300")
    assert held.returncode == 0, held.stdout + held.stderr
    assert re.search(r"^completed: 3000 steps in \S+ s \(\S+ steps/s\), 1 round trip per step$", held.stdout, re.M)
    extrapolated = cosim("run", "examples/paper/coupling.toml", "--transport", "memory", "--no-plots", "--out",
                         str(tmp_path / "extrapolated"), "--set", "coordinator.coupling=extrapolate",
                         "--set", "coordinator.coupling_order=1")
    assert extrapolated.returncode == 0, extrapolated.stdout + extrapolated.stderr
    assert "  coupling extrapolate (order 1): 1 pass per step (subsystem steps per macro step" in extrapolated.stdout
    assert "passes per step" not in extrapolated.stdout and "trips per step" in extrapolated.stdout


# -- options and their help --------------------------------------------------------------------------------
def test_the_router_has_no_router_wait():
    assert "--router-wait" not in help_text("router")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["router", "--router-wait", "5"])
    for command in (["serve", "services/paper_a.py:SubsystemA", "--name", "A"], ["coordinate", "x.toml"],
                    ["watch", "demo"]):
        assert build_parser().parse_args([*command, "--router-wait", "5"]).router_wait == 5.0


def test_the_help_of_coordinate_gives_the_run_default():
    assert "--run RUN run id shared with the services (default: default)" in help_text("coordinate")
    assert build_parser().parse_args(["coordinate", "x.toml"]).run == "default"


def test_the_help_of_run_gives_the_default_out_directory():
    text = help_text("run")
    assert "--out DIR output directory (default: runs/<SYSTEM without .toml>, e.g. runs/fig6a for " \
           "examples/paper/fig6a.toml; files of the same name in two folders share it: give one of them --out)" in text
    assert "The plots and logs/*.log an earlier run left in DIR are removed when the new run starts" in text


# -- the default output directory --------------------------------------------------------------------------
def test_the_examples_system_files_have_distinct_default_out_directories():
    systems = [p for p in sorted((ROOT / "examples").rglob("*.toml")) if "[[subsystem]]" in p.read_text()]
    assert len(systems) > 10
    stems: dict[str, Path] = {}
    for path in systems:
        assert path.stem not in stems, f"{path} and {stems[path.stem]} would both write to runs/{path.stem}"
        stems[path.stem] = path


def test_without_out_a_run_writes_to_runs_and_the_file_name(tmp_path):
    proc = cosim("run", str(FIG6A), "--transport", "memory", "--no-plots", "--set", "run.t_end=0.5", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "  results in runs/fig6a/: results.csv, summary.json" in proc.stdout
    assert (tmp_path / "runs" / "fig6a" / "summary.json").is_file()


# -- an earlier run in the same directory ------------------------------------------------------------------
def earlier_run(out: Path) -> None:
    """What an earlier ``cosim run`` (zenoh, with plots) leaves in ``out``, and files of the user's own."""
    (out / "logs").mkdir(parents=True)
    (out / "summary.json").write_text(json.dumps({"status": "completed"}))
    for name in PLOT_FILES:
        (out / name).write_bytes(b"an earlier run's plot")
    for name in ("A.log", "B.log", "C.log"):
        (out / "logs" / name).write_text("an earlier run's service\n")
    (out / "notes.txt").write_text("mine")
    (out / "logs" / "notes.txt").write_text("mine")


def test_a_no_plots_run_removes_an_earlier_runs_plots_and_logs(tmp_path):
    out = tmp_path / "out"
    earlier_run(out)
    proc = cosim("run", str(FIG6A), "--transport", "memory", "--no-plots", "--set", "run.t_end=0.5",
                 "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"  removed from {out}/ what an earlier run left there: z.png, s.png, g.png, outputs.png, " \
           "logs/ (3 files)" in proc.stdout
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == [
        ".cosim-lock", "logs", "logs/notes.txt", "notes.txt", "results.csv", "summary.json"]  # the lock: one writer
    assert json.loads((out / "summary.json").read_text())["steps"] == 5


def test_a_zenoh_run_keeps_only_its_own_logs(tmp_path):
    out = tmp_path / "out"
    earlier_run(out)
    (out / "logs" / "notes.txt").unlink()
    proc = cosim("run", str(FIG6A), "--no-plots", "--set", "run.t_end=0.5", "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["A.log", "B.log"]
    assert "an earlier run" not in (out / "logs" / "A.log").read_text()
    assert not any((out / name).exists() for name in PLOT_FILES)


def test_plots_in_a_directory_without_a_run_are_left_alone(tmp_path):
    (tmp_path / "z.png").write_bytes(b"not cosim's")
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "x.log").write_text("not cosim's")
    assert clear_earlier_run(tmp_path) == []
    assert (tmp_path / "z.png").is_file() and (tmp_path / "logs" / "x.log").is_file()
    quiet = cosim("run", str(FIG6A), "--transport", "memory", "--no-plots", "-q", "--set", "run.t_end=0.5",
                  "--out", str(tmp_path))
    assert quiet.returncode == 0 and "removed" not in quiet.stdout
    assert (tmp_path / "z.png").is_file()  # it held no run when this one started

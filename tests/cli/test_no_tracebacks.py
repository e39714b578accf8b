"""What a user types that cannot work ends in one sentence and an exit code, never a traceback, before anything
starts: an FMU without a binary for this platform (``cosim fmu``), a time grid too fine to count, a string or a
boolean where the system file wants a number, and an exception of a supplier's code in this process (memory).

Each command runs as a user runs it, in its own process (``python -m cosim_bus.cli``).
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ROOT / "services"
FIG6A = ROOT / "examples" / "paper" / "fig6a.toml"


def cosim(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)


def _no_traceback(proc: subprocess.CompletedProcess[str]) -> None:
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stdout + proc.stderr


def _one_line(proc: subprocess.CompletedProcess[str]) -> str:
    """The error, which must be the only line on stderr."""
    _no_traceback(proc)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


# -- an FMU that cannot be loaded here ----------------------------------------------------------------------

def _model_exchange_fmu_for_another_platform(tmp_path: Path) -> tuple[Path, str, str]:
    """The paper's A as a Model Exchange FMU whose only binary is for another platform: its path, the binary it
    would need here and the platform folder it has."""
    from cosim_bus.fmi import platform_folder

    here = platform_folder(2)[0]
    other, suffix = ("linux64", ".so") if here != "linux64" else ("win64", ".dll")
    path = tmp_path / "elsewhere.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", (ROOT / "examples" / "fmu" / "paper_a" / "modelDescription.xml").read_text())
        z.writestr(f"binaries/{other}/paper_a{suffix}", b"a library for another platform")
    return path, f"binaries/{here}/paper_a{platform_folder(2)[1]}", other


def test_cosim_fmu_on_a_model_exchange_fmu_without_this_platform_says_so_in_one_line(tmp_path):
    pytest.importorskip("fmpy")
    fmu, needed, other = _model_exchange_fmu_for_another_platform(tmp_path)
    reason = f"it has no binary for this platform ({needed}); it has: {other}"
    proc = cosim("fmu", str(fmu))
    assert proc.returncode == 1, proc.stdout + proc.stderr  # cosim fmu's verdict "would refuse", as for any FMU
    assert _one_line(proc) == f"cosim-bus would refuse elsewhere.fmu: {reason}"
    # the report still tells what the FMU is, from its model description
    assert proc.stdout.splitlines()[0].startswith("elsewhere.fmu: PaperA, FMI 2.0 Model Exchange (paper_a); "
                                                  f"binaries: {other}")
    assert "    y  relative order 2: y = x1, y' = x2, y'' = der(x2) (depends on u)" in proc.stdout
    # cosim run says the same of it, as a configuration error
    run = cosim("run", "examples/fmu/fig6a_fmu.toml", "--transport", "memory", "--out", str(tmp_path / "out"),
                "--set", f'subsystem.A.source="{fmu}"')
    assert run.returncode == 2
    assert _one_line(run).endswith(f"subsystem.A.source: elsewhere.fmu: {reason}")


# -- a time grid too fine to count ----------------------------------------------------------------------------

@pytest.mark.parametrize("extra", [(), ("--set", "run.output_interval=1e300")], ids=["grid", "output interval"])
def test_a_grid_whose_step_count_overflows_is_a_configuration_error(tmp_path, extra):
    proc = cosim("run", str(FIG6A), "--transport", "memory", "--out", str(tmp_path / "out"),
                 "--set", "run.dt=1e-300", "--set", "run.t_end=1e300", *extra)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert _one_line(proc) == (f"cosim: configuration error: {FIG6A}: run.t_end / run.dt: 1e+300 s / 1e-300 s is "
                               "more than 1e9 steps; increase dt or shorten t_end")
    assert not (tmp_path / "out").exists()


def test_an_output_interval_too_many_steps_to_count_is_named(tmp_path):
    proc = cosim("run", str(FIG6A), "--transport", "memory", "--out", str(tmp_path / "out"),
                 "--set", "run.dt=5e-324", "--set", "run.t_end=1e-320", "--set", "run.output_interval=1")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert _one_line(proc) == (f"cosim: configuration error: {FIG6A}: run.output_interval: 1 s is too many steps of "
                               "run.dt = 4.94066e-324 s to count; give a longer dt")


# -- values of the wrong type in a system file -------------------------------------------------------------

def _fig6a(tmp_path: Path, old: str, new: str) -> Path:
    text = FIG6A.read_text().replace("../../services/", f"{SERVICES}/")
    assert old in text
    path = tmp_path / "sys.toml"
    path.write_text(text.replace(old, new))
    return path


def test_a_string_for_a_number_and_a_boolean_for_an_integer_are_refused(tmp_path):
    system = _fig6a(tmp_path, "dt = 0.1          # s", 'dt = "0.1"        # s').read_text()
    system = system.replace("\nn = 1\n", "\nn = true\n")
    (tmp_path / "sys.toml").write_text(system)
    proc = cosim("run", str(tmp_path / "sys.toml"), "--transport", "memory", "--out", str(tmp_path / "out"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    _no_traceback(proc)
    assert proc.stderr.splitlines() == [
        f"cosim: configuration error: {tmp_path / 'sys.toml'}: 2 problems:",
        "  - run.dt: input should be a valid number (got '0.1')",
        "  - coordinator.n: input should be a valid integer (got True)",
    ]
    assert not (tmp_path / "out").exists()


def test_set_values_are_toml_a_number_stays_a_number_and_a_quoted_one_is_a_string(tmp_path):
    system = _fig6a(tmp_path, "t_end = 10.0", "t_end = 10")  # an integer where a float is wanted: accepted
    proc = cosim("describe", str(system), "--set", "run.dt=0.1", "--set", "coordinator.n=2")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = cosim("describe", str(system), "--set", 'run.dt="0.1"')
    assert proc.returncode == 2
    assert _one_line(proc) == (f"cosim: configuration error: {system}: run.dt: input should be a valid number "
                               "(got '0.1')")


# -- a supplier's exception, in this process -------------------------------------------------------------

SUPPLIER = f'''import sys
sys.path.insert(0, {str(SERVICES)!r})
from paper_b import SubsystemB


class Broken(SubsystemB):
    def describe(self):
        raise RuntimeError("licence server unreachable")
'''


def _broken(tmp_path: Path) -> Path:
    (tmp_path / "broken.py").write_text(SUPPLIER)
    return _fig6a(tmp_path, f"{SERVICES}/paper_b.py:SubsystemB", "broken.py:Broken")


def _refused(tmp_path: Path, system: Path) -> str:
    return (f"cosim: configuration error: {system}: subsystem.B.source: Broken raised RuntimeError: licence server "
            f"unreachable (at {tmp_path / 'broken.py'}:8, in describe)")


@pytest.mark.parametrize("command", ["describe", "run"])
def test_a_supplier_exception_in_memory_is_one_line(tmp_path, command):
    system = _broken(tmp_path)
    args = ("run", str(system), "--transport", "memory", "--out", str(tmp_path / "out")) if command == "run" else \
        ("describe", str(system))
    proc = cosim(*args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert _one_line(proc) == _refused(tmp_path, system)


def test_with_verbose_the_traceback_is_printed_too(tmp_path):
    system = _broken(tmp_path)
    proc = cosim("run", str(system), "--transport", "memory", "--out", str(tmp_path / "out"), "--verbose",
                 cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback (most recent call last):" in proc.stderr
    assert f'File "{tmp_path / "broken.py"}", line 8, in describe' in proc.stderr
    assert proc.stderr.splitlines()[-1] == _refused(tmp_path, system)


def test_simulate_in_memory_prints_no_traceback(tmp_path):
    """From Python, a supplier's exception is in the summary's message (file and line); the traceback goes where
    the program's logging sends it, and nowhere without a logging configuration."""
    _broken(tmp_path)
    script = (f"import cosim_bus\n"
              f"try:\n"
              f"    cosim_bus.simulate({str(tmp_path / 'sys.toml')!r})\n"
              f"except cosim_bus.ConfigError as exc:\n"
              f"    print(exc)\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stderr == ""
    assert proc.stdout.strip() == _refused(tmp_path, tmp_path / "sys.toml").removeprefix("cosim: configuration error: ")

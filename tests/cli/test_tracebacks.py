"""An exception a supplier's code raises: the failure names the file, line and function it came from, under
either transport; the whole traceback is printed with ``--verbose`` (memory: from this process; zenoh: from
the service's ``logs/NAME.log``), and otherwise the outcome says where to find it. Results are kept."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ROOT / "services"

SUPPLIER = f'''import sys
sys.path.insert(0, {str(SERVICES)!r})
from paper_b import SubsystemB


class Broken(SubsystemB):
    def step(self, t, dt, u):
        if t > 0.25:
            self.spring_breaks()
        return super().step(t, dt, u)

    def spring_breaks(self):
        raise ValueError("spring broke")
'''


def _system(tmp_path: Path) -> Path:
    (tmp_path / "broken.py").write_text(SUPPLIER)
    text = (ROOT / "examples" / "paper" / "fig6a.toml").read_text()
    text = text.replace("../../services/paper_b.py:SubsystemB", "broken.py:Broken")
    text = text.replace("../../services/", f"{SERVICES}/")
    path = tmp_path / "sys.toml"
    path.write_text(text)
    return path


def _run(system: Path, out: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(system), "--no-plots", "--out",
                           str(out), *flags], cwd=system.parent, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
def test_the_failure_names_where_the_supplier_raised(tmp_path, transport):
    system = _system(tmp_path)
    proc = _run(system, tmp_path / "out", "--transport", transport)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    where = f"(at {tmp_path / 'broken.py'}:13, in spring_breaks)"
    assert (f"failed: failed at step 3 (t = 0.3 s): subsystem B failed on the step request: Broken raised "
            f"ValueError: spring broke {where}") in proc.stdout
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    if transport == "memory":
        assert proc.stdout.rstrip().endswith("the whole traceback: the same command with --verbose")
    else:
        assert proc.stdout.rstrip().endswith(f"the whole traceback: {tmp_path / 'out' / 'logs' / 'B.log'}")
    assert len((tmp_path / "out" / "results.csv").read_text().splitlines()) == 1 + 4  # rows of t = 0 ... 0.3


@pytest.mark.parametrize("transport", ["memory", "zenoh"])
def test_verbose_prints_the_whole_traceback(tmp_path, transport):
    system = _system(tmp_path)
    proc = _run(system, tmp_path / "out", "--transport", transport, "--verbose")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    shown = proc.stderr if transport == "memory" else proc.stdout
    frames = shown[shown.index("Traceback (most recent call last):"):]
    assert f'File "{tmp_path / "broken.py"}", line 9, in step' in frames
    assert f'File "{tmp_path / "broken.py"}", line 13, in spring_breaks' in frames
    assert 'raise ValueError("spring broke")' in frames and "ValueError: spring broke" in frames
    assert "--verbose" not in proc.stdout.splitlines()[-1]

"""The package passes mypy with the project's configuration (pyproject.toml, [tool.mypy]: strict, over cosim_bus)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_strict_is_clean():
    mypy = shutil.which("mypy", path=str(Path(sys.executable).parent)) or shutil.which("mypy")
    assert mypy, "mypy is part of the test extras: pip install -e '.[test]'"
    proc = subprocess.run([mypy, "--config-file", "pyproject.toml", "--python-executable", sys.executable,
                           "cosim_bus"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr

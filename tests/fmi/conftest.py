"""The example FMUs of examples/fmu with the features of tool exports, built once for the FMU tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from ..conftest import load_script

ROOT = Path(__file__).resolve().parents[2]
build = load_script(ROOT / "examples" / "fmu" / "build.py", "fmu_conftest_build")


@pytest.fixture(scope="session")
def tool_fmus(tmp_path_factory) -> dict[str, Path]:
    """oscillator, sine_source, ports, oscillator_cs, oscillator3_cs, paper_a3: built into a temporary folder."""
    if build.compiler() is None:
        pytest.skip("no C compiler to build the example FMUs")
    out = tmp_path_factory.mktemp("tool_fmus")
    names = ("oscillator", "sine_source", "ports", "oscillator_cs", "oscillator3_cs", "paper_a3")
    return {name: build.build(ROOT / "examples" / "fmu" / name, out) for name in names}

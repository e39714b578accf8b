"""What is installed is what the test extra pins: a drift is named here, not met as a random lint or type failure.

The test extra of pyproject.toml pins exactly (``==``) the tools whose verdict changes between releases (ruff,
mypy) and the libraries whose type stubs mypy reads (numpy, pydantic). An environment made some other way (an
older venv, a package upgraded by hand) would give another verdict; this test says which package and how to
mend it.
"""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_PIN = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*==\s*([^\s;,]+)\s*$")


def exact_pins(requirements: list[str]) -> dict[str, str]:
    """The ``name==version`` entries of a list of requirements, by normalised name."""
    pins: dict[str, str] = {}
    for requirement in requirements:
        match = _PIN.match(requirement)
        if match:
            pins[re.sub(r"[-_.]+", "-", match.group(1)).lower()] = match.group(2)
    return pins


def drifts(pins: dict[str, str], installed: dict[str, str | None]) -> list[str]:
    """One sentence per pinned package whose installed version differs from its pin (or that is missing)."""
    out = []
    for name, wanted in sorted(pins.items()):
        have = installed.get(name)
        if have is None:
            out.append(f"{name} is pinned to {wanted} but not installed")
        elif have != wanted:
            out.append(f"{name} {have} is installed but the test extra pins {name}=={wanted}")
    return out


def test_the_test_extra_pins_the_tools_and_the_stubs_mypy_reads():
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["test"]
    pins = exact_pins(extra)
    assert {"ruff", "mypy", "numpy", "pydantic"} <= set(pins), pins


def test_installed_versions_are_the_pinned_ones():
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["test"]
    pins = exact_pins(extra)
    installed: dict[str, str | None] = {}
    for name in pins:
        try:
            installed[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            installed[name] = None
    problems = drifts(pins, installed)
    if problems:
        pytest.fail("; ".join(problems) + ". Reinstall the test extra in a fresh virtual environment: "
                    "python3 -m venv .venv && .venv/bin/pip install -e '.[test]'")


def test_a_drift_is_named():
    pins = exact_pins(["ruff==0.17.8", "mypy==2.5.0", "pytest>=8,<10", "Pydantic_Core == 2.50.5"])
    assert pins == {"ruff": "0.17.8", "mypy": "2.5.0", "pydantic-core": "2.50.5"}
    assert drifts(pins, {"ruff": "0.17.8", "mypy": "2.4.0", "pydantic-core": None}) == [
        "mypy 2.4.0 is installed but the test extra pins mypy==2.5.0",
        "pydantic-core is pinned to 2.50.5 but not installed",
    ]

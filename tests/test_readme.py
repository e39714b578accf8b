"""The README's Python and its minimal supplier run as shown: each ```python block followed by "prints" prints
the block after it, and examples/supplier is the class and system file the README shows, whose `cosim run`
prints what the README shows (but for ports, process ids and times)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter

import pytest

from .conftest import ROOT

README = ROOT / "README.md"
SUPPLIER = ROOT / "examples" / "supplier"
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```\n", flags=re.S | re.M)


def blocks() -> list[tuple[str, str, str]]:
    """(language, text, what follows up to the next block) of every fenced block of the README."""
    text = README.read_text(encoding="utf-8")
    found = list(_FENCE.finditer(text))
    return [(m.group(1), m.group(2), text[m.end():found[i + 1].start()] if i + 1 < len(found) else "")
            for i, m in enumerate(found)]


def printed(language: str, code: str) -> list[tuple[str, str]]:
    """(code, what the README says it prints) for the blocks of ``language`` followed by "prints"."""
    found = blocks()
    return [(text, found[i + 1][1]) for i, (lang, text, after) in enumerate(found)
            if lang == language and after.strip() == "prints" and code in text]


PYTHON = printed("python", "import cosim_bus")


def test_the_readme_shows_python_that_prints():
    assert len(PYTHON) >= 1


@pytest.mark.parametrize(("code", "shown"), PYTHON)
def test_a_python_block_prints_what_the_readme_shows(code, shown):
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == shown


def test_the_readme_shows_the_minimal_supplier_as_its_files_hold_it():
    shown = {lang: text for lang, text, _ in blocks() if "class Mass(Subsystem)" in text or "mass.py:Mass" in text}
    assert shown.get("python") == (SUPPLIER / "mass.py").read_text(encoding="utf-8")
    assert shown.get("toml") == (SUPPLIER / "two_masses.toml").read_text(encoding="utf-8")


def _comparable(lines: list[str], out: str) -> Counter[str]:
    """The lines of a ``cosim run`` console without what changes from run to run (ports, process ids, times;
    the order in which the subsystems were found), the output directory written as the README's."""
    kept: Counter[str] = Counter()
    for line in lines:
        if line.startswith("  waiting for "):  # only when the services take a moment to come up
            continue
        if line.startswith("  router on "):
            line = re.sub(r"\d+", "N", line)
        line = re.sub(r"^completed: (\d+) steps in [\d.]+ s \([\d,]+ steps/s\)", r"completed: \1 steps in T", line)
        kept[line.replace(f"results in {out}/", "results in runs/two_masses/")] += 1
    return kept


def test_the_minimal_supplier_runs_as_the_readme_shows(tmp_path):
    command = "cosim run examples/supplier/two_masses.toml"
    assert any(lang == "sh" and text == command + "\n" for lang, text, _ in blocks())
    (shown,) = [want for text, want in printed("sh", command)]
    out = tmp_path / "two_masses"
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", *command.split()[1:], "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert _comparable(proc.stdout.splitlines(), str(out)) == _comparable(shown.splitlines(), "runs/two_masses")
    assert sorted(p.name for p in (out / "logs").iterdir()) == ["A.log", "B.log"]

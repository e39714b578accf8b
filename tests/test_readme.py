"""The README's Python runs as shown: each ```python block followed by "prints" prints the block after it."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from .conftest import ROOT

README = ROOT / "README.md"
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

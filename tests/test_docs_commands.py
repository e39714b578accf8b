"""Every `cosim ...` command the README and the guides show still parses, and the system files and
supplier classes it names exist (the commands that need a bus are not run here; the quick start is run by
tests/scenarios/test_paper.py and tests/bus/)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from cosim_bus.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "examples").glob("*/README.md"))]
# a command line in a code block: optional .venv/bin/, then cosim and a subcommand; continuation lines joined
_LINE = re.compile(r"^\s*(?:\.venv/bin/)?cosim ([a-z]+\b.*)$")


def commands() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        lines = doc.read_text(encoding="utf-8").splitlines()
        in_code = False
        i = 0
        while i < len(lines):
            line = lines[i]
            if line.strip().startswith("```"):
                in_code = not in_code
            elif in_code or line.startswith("    "):
                m = _LINE.match(line.split("  #")[0])
                if m and "(" not in m.group(1) and "──" not in line:  # skip printed output and diagrams
                    text = m.group(1)
                    while text.rstrip().endswith("\\") and i + 1 < len(lines):
                        i += 1
                        text = text.rstrip()[:-1] + " " + lines[i].strip()
                    found.append((f"{doc.relative_to(ROOT)}:{i + 1}", text.split("#")[0].strip()))
            i += 1
    return found


CASES = commands()


def test_the_docs_show_commands():
    assert len(CASES) > 20


@pytest.mark.parametrize(("where", "text"), CASES, ids=[w for w, _ in CASES])
def test_command_parses_and_names_real_files(where, text):
    args = build_parser().parse_args(shlex.split(text))
    system = getattr(args, "system", None)
    if system and not system.startswith(("/tmp/", "SYSTEM")):
        assert (ROOT / system).is_file(), f"{where}: {system} does not exist"
    target = getattr(args, "target", None)
    if target and "/" in target.rpartition(":")[0]:
        assert (ROOT / target.rpartition(":")[0]).is_file(), f"{where}: {target} does not exist"


#: the guides whose commands are bare `cosim` and `python`: each says first how those are found
GUIDES = [ROOT / "README.md", ROOT / "bench" / "README.md", ROOT / "docs" / "multi-machine.md",
          *sorted((ROOT / "examples").glob("*/README.md"))]
_BARE = re.compile(r"^(?:\$ )?(?:cosim|python) ")


def _first_bare_command(lines: list[str]) -> int | None:
    """The line number of the first bare `cosim`/`python` command of a ```sh block or after `$ `."""
    block = None
    for i, line in enumerate(lines):
        if line.startswith("```"):
            block = None if block is not None else line[3:].strip()
        elif (block == "sh" or line.startswith("$ ")) and _BARE.match(line):
            return i
    return None


@pytest.mark.parametrize("doc", GUIDES, ids=[str(d.relative_to(ROOT)) for d in GUIDES])
def test_a_guide_says_to_activate_the_virtual_environment_before_its_commands(doc):
    lines = doc.read_text(encoding="utf-8").splitlines()
    first = _first_bare_command(lines)
    assert first is not None, f"{doc.relative_to(ROOT)} shows no bare command: drop it from GUIDES"
    said = next((i for i, line in enumerate(lines) if "`. .venv/bin/activate`" in line), None)
    assert said is not None and said < first, \
        f"{doc.relative_to(ROOT)}:{first + 1}: say before it that the commands need `. .venv/bin/activate`"
    if doc.name == "README.md" and doc.parent == ROOT:  # right after the Quick start
        assert lines.index("## Quick start") < said < lines.index("## Across machines")

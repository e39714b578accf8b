"""The rules ``cosim acl`` writes say, on their first line, the command that makes them again: every option
that shapes them (runs, coordinator, suppliers, watchers, --by), so that running that line gives the same file.
Its message after --out names the watchers too."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cosim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim_bus.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.parametrize("options", [
    (),
    ("--watcher", "ops", "--watcher", "ops-2"),
    ("--coordinator", "bcc.example", "--supplier", "A=sup-a.example", "--by", "both", "--run", "other"),
])
def test_the_first_line_is_the_command_that_makes_the_file_again(tmp_path, options):
    made = cosim("acl", "examples/paper/fig6a.toml", "--run", "demo", *options, "--out", str(tmp_path / "a.json5"))
    assert made.returncode == 0, made.stderr
    text = (tmp_path / "a.json5").read_text()
    first = text.splitlines()[0]
    assert first.startswith("// cosim acl examples/paper/fig6a.toml --run demo")
    words = shlex.split(first[len("// "):])
    assert words[:2] == ["cosim", "acl"] and all(o in words for o in options)
    again = cosim(*words[1:], "--out", str(tmp_path / "b.json5"))
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "b.json5").read_text() == text
    said = made.stdout.strip()
    assert said.endswith("; watchers = ops, ops-2)" if "--watcher" in options else "B = B)")

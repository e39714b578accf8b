"""docs/security.md: every ``cosim`` command it shows parses."""

from __future__ import annotations

import argparse
import itertools
import re
import shlex

import pytest

from cosim_bus.cli import build_parser

from ..bus.conftest import ROOT

DOC = ROOT / "docs" / "security.md"


def _commands() -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", DOC.read_text(), flags=re.S)
    lines = [line.split(" #")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("cosim ")]


def test_the_guide_shows_the_deployment_commands():
    names = [c.split()[1] for c in _commands()]
    for command in ("acl", "router", "serve", "coordinate", "watch"):
        assert command in names, command


@pytest.mark.parametrize("command", _commands())
def test_each_command_parses_into_what_it_says(command):
    words = shlex.split(command)[1:]
    parser = build_parser()
    args = parser.parse_args(words)
    assert args.func.__name__ == f"cmd_{words[0]}"  # the subcommand the line names
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[words[0]]
    dest = {flag: a.dest for a in sub._actions for flag in a.option_strings}
    # every "--flag value" of the line lands in that option (repeatable flags hold it among their values)
    for flag, value in itertools.pairwise(words):
        if not flag.startswith("--") or value.startswith("--"):
            continue
        got = getattr(args, dest[flag])
        if isinstance(got, list | tuple):
            assert value in [str(v) for v in got], (flag, value, got)
        elif not isinstance(got, bool):
            assert str(got) == value or _number(got) == _number(value), (flag, value, got)


def _number(v: object) -> float | None:
    try:
        return float(str(v))
    except ValueError:
        return None

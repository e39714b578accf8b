"""docs/security.md: every ``cosim`` command it shows parses."""

from __future__ import annotations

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
def test_each_command_parses(command):
    args = build_parser().parse_args(shlex.split(command)[1:])
    assert args.func is not None

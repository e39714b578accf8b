"""``--set subsystem.X.inputs.U=SOURCE`` replaces an input's source whatever shape each has: a name may replace
a table (``{ from = [...], gain = ..., offset = ... }``) and a table a name; other tables stay whole."""

from __future__ import annotations

import pytest

from cosim_bus.config import parse_system
from cosim_bus.errors import ConfigError


def _raw():
    return {
        "run": {"dt": 0.1, "t_end": 1.0},
        "subsystem": [
            {"name": "A", "source": "a.py:A", "inputs": {"F": {"from": ["z", "B.y"], "gain": [1.0, -2.0]}}},
            {"name": "B", "source": "b.py:B", "inputs": {"u": "z"}},
        ],
        "boundary": [{"name": "z"}],
        "constraint": [{"name": "c", "outputs": {"A.y": 1.0}}],
    }


def test_a_name_replaces_an_inputs_table():
    config = parse_system(_raw(), ["subsystem.A.inputs.F=B.y"])
    link = config.subsystem("A").links()["F"]
    assert link.terms() == [("B.y", 1.0)] and link.offset == 0.0


def test_a_table_replaces_an_inputs_name():
    config = parse_system(_raw(), ['subsystem.B.inputs.u={ from = "A.y", gain = 3.0, offset = 0.5 }'])
    link = config.subsystem("B").links()["u"]
    assert link.terms() == [("A.y", 3.0)] and link.offset == 0.5


def test_a_name_still_cannot_replace_another_table():
    with pytest.raises(ConfigError) as info:
        parse_system(_raw(), ["subsystem.A.inputs=z"])
    assert info.value.problems == [
        "--set subsystem.A.inputs: subsystem.A.inputs is a table; set one of its keys instead"]

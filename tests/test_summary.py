"""A run's summary reads as summary.json does: by attribute (``summary.status``) and, read-only, by key
(``summary["status"]``), with the file's keys in the file's order."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

import pytest

from cosim_bus import simulate
from cosim_bus.runtime.results import RunSummary

from .conftest import PAPER


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig6a")
    result = simulate(PAPER / "fig6a.toml", out=out, overrides=("run.t_end=1",))
    return result.summary, json.loads((out / "summary.json").read_text(encoding="utf-8"))


def test_the_summary_is_a_mapping_of_the_keys_of_summary_json(run):
    summary, written = run
    assert isinstance(summary, Mapping)
    assert list(summary) == list(summary.keys()) == list(written) and len(summary) == len(written)
    for key, value in written.items():
        assert key in summary
        got = summary[key]
        assert got is getattr(summary, key), key
        if value is None and isinstance(got, float):  # JSON has no NaN: the file writes null
            assert math.isnan(got), key
        else:
            assert got == value, key
    assert summary["status"] == "completed" and summary["steps"] == 10
    assert summary["final_z"] == written["final_z"] and dict(summary)["converged"] is summary.converged
    assert summary.get("status") == "completed" and summary.get("no such key") is None


def test_a_key_summary_json_does_not_hold_is_a_key_error(run):
    summary, _ = run
    assert "no such key" not in summary and 1 not in summary and ["status"] not in summary
    with pytest.raises(KeyError, match=r"summary\.json has no key 'stat'"):
        summary["stat"]
    assert "__init__" not in summary  # attributes that are no keys of the file stay out of the mapping
    with pytest.raises(KeyError):
        summary["__init__"]


def test_the_mapping_is_read_only_and_follows_the_attributes(run):
    summary, _ = run
    with pytest.raises(TypeError):
        summary["status"] = "failed"  # type: ignore[index]
    copy = RunSummary(**dict(summary))
    assert copy == summary
    copy.status = "failed"
    assert copy["status"] == "failed" and summary["status"] == "completed"

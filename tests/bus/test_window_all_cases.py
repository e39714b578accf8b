"""Window form against exact form on every paper case: every column within 1e-6 (in memory, where the
messages are the same as on the bus)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import PAPER, paper_system

CASES = sorted(p.stem for p in PAPER.glob("*.toml"))


@pytest.mark.parametrize("case", CASES)
def test_window_matches_exact(case, tmp_path):
    got = {}
    for mode in ("exact", "window"):
        summary = run_memory(paper_system(case, f"coordinator.zquery={mode}"), tmp_path / mode)
        got[mode] = (summary, np.array(read_results(tmp_path / mode / "results.csv")[1]))
    (se, a), (sw, b) = got["exact"], got["window"]
    assert se.status == sw.status and a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-6, equal_nan=True)
    n = se.config["coordinator"]["n"]
    assert se.round_trips == 2 + se.steps * (n + 1)
    # the window serves the fast iterations: far fewer round trips than one per iteration
    assert sw.round_trips <= 2 + se.steps + sw.window_fallbacks
    assert sw.round_trips < se.round_trips or n == 1

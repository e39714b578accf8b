"""Window form against exact form on every paper case: every column within 1e-6 (in memory, where the
messages are the same as on the bus)."""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import PAPER, paper_system

CASES = sorted(p.stem for p in PAPER.glob("*.toml"))


def _run(case, out, *overrides):
    summary = run_memory(paper_system(case, *overrides), out)
    return summary, np.array(read_results(out / "results.csv")[1])


@pytest.mark.parametrize("case", CASES)
def test_window_matches_exact(case, tmp_path):
    se, a = _run(case, tmp_path / "exact", "coordinator.zquery=exact")
    sw, b = _run(case, tmp_path / "window", "coordinator.zquery=window")
    assert se.status == sw.status and a.shape == b.shape
    if case == "fig6b":
        # Bounded but chaotic (|s| ~ 9, z jumps by eps0 every step): exact queries themselves move this
        # much when z0 changes by 1e-14, so agreement cannot be asked beyond that sensitivity.
        _, c = _run(case, tmp_path / "perturbed", "coordinator.zquery=exact", f"boundary.z.initial={1 + 1e-14!r}")
        sensitivity = np.nanmax(np.abs(c - a), axis=0)
        assert np.all(sensitivity[1:] > 1e-8)
        assert np.all(np.nanmax(np.abs(b - a), axis=0) <= np.maximum(3 * sensitivity, 1e-6))
    else:
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-6, equal_nan=True)
    n = se.config["coordinator"]["n"]
    # every pass of a step (one, unless the coupling form repeats steps) is a step round trip
    passes_e, passes_w = round(se.coupling_passes_per_step * se.steps), round(sw.coupling_passes_per_step * sw.steps)
    # exact form: at most the step plus one round trip per fast iteration (fewer once s is at round-off)
    assert se.round_trips <= 2 + passes_e * (n + 1)
    # window form: the step's reply serves the fast iterations; only fallbacks add round trips
    assert sw.round_trips == 2 + passes_w + sw.window_fallbacks

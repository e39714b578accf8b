"""Windows over inputs that also take outputs (ordinary links): the refrigeration branch in its reduced
form, where B's mass flow is -merge_A + line.mdot (``eliminate = true``).

    coordinator ── memory ──┬── A, B  (evaporators; B.mdot <- -merge_A + line.mdot)
                            └── line  (suction line; line.p <- A.p)

The step reply's window of B spans merge_A and line.mdot (whose value at the new state is not known when
the step is sent): one round trip per step, as for inputs fed by z alone, with the exact form's results.
"""

from __future__ import annotations

import numpy as np

from cosim_bus.config import load_system
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT

REDUCED = ROOT / "examples" / "refrigeration" / "branch_reduced.toml"


def rows(out):
    header, data = read_results(out / "results.csv")
    return header, np.array(data)


def test_a_linked_input_is_covered_by_the_window(tmp_path):
    exact = run_memory(load_system(REDUCED, ["coordinator.zquery=exact"]), tmp_path / "exact")
    window = run_memory(load_system(REDUCED, []), tmp_path / "window")
    assert exact.status == window.status == "completed"
    assert window.round_trips_per_step < 1.05 < 2.5 < exact.round_trips_per_step
    h1, a = rows(tmp_path / "exact")
    h2, b = rows(tmp_path / "window")
    assert h1 == h2
    np.testing.assert_allclose(b[:, :-1], a[:, :-1], rtol=0, atol=1e-10)


def test_linked_outputs_beyond_the_window_fall_back_to_exact_queries(tmp_path):
    # a window barely wider than the last prediction error: the outputs often land outside it
    window = run_memory(load_system(REDUCED, ["coordinator.window_growth=1.0"]), tmp_path / "narrow")
    run_memory(load_system(REDUCED, ["coordinator.zquery=exact"]), tmp_path / "exact")
    assert window.status == "completed" and window.window_fallbacks > 0
    _, a = rows(tmp_path / "exact")
    _, b = rows(tmp_path / "narrow")
    np.testing.assert_allclose(b[:, :-1], a[:, :-1], rtol=0, atol=1e-10)

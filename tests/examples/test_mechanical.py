"""Two mass-spring-damper chains rigidly holding one load (examples/mechanical) against the monolithic
full-knowledge reference.

    support ── A: m─m ──┐                 common-flow junction, all three bodies decide their velocity:
                        ├── load ◀ F0 sin(w t), g      z = the three connection forces
    support ── B: m─m─m ┘                 rows x_A = x_B, x_A = x_load (index 3), z_A + z_B + z_load = 0

The test runs the first 2 s of holding.toml at dt = 0.01 and 0.001 (the README's table covers 4 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import check_published, load_example

acc = load_example("mechanical")


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return acc.accuracy_table(t_end=2.0, work_dir=tmp_path_factory.mktemp("mechanical"))


def test_the_reference_is_rigid_and_balanced(table):
    ref = table["reference"]
    assert ref["status"] == 0
    assert ref["force_balance"] < 1e-9  # the massless connection exerts no net force
    assert 0.1 < ref["max_abs_x"] < 0.5
    assert all(10 < v < 100 for v in ref["max_abs_z"].values())


def test_index_three_runs_complete(table):
    for r in table["rows"]:
        assert r["status"] == "completed" and r["converged"], r
        assert r["index"] == {"grip_eq_B": 3, "grip_eq_load": 3, "grip_sum": 1}


def test_positions_forces_and_the_constraint_are_first_order(table):
    _, fine = table["rows"]
    assert fine["A.x"] < 1e-3 and fine["z.grip_load"] < 0.5
    for key in acc.KEYS:
        assert 0.85 < fine[f"order {key}"] < 1.2, key
    assert fine["max_abs_g"] < 2e-4 and 0.8 < fine["order max_abs_g"] < 1.2


def test_reference_forces_match_the_cosimulated_ones_on_the_grid(tmp_path):
    ref = acc.Reference()
    at = ref.columns(ref.solve(0.5))
    _, cols = acc.compare.run(acc.SYSTEM, ["run.t_end=0.5"], tmp_path)
    r = at(cols["t"])
    late = cols["t"] > 0.1
    for key in ("z.grip_A", "z.grip_B", "z.grip_load"):
        assert np.max(np.abs(cols[key][late] - r[key][late])) < 0.05 * np.max(np.abs(r[key]))


def test_the_committed_json_and_the_readme_hold_these_numbers(tmp_path):
    coarse = acc.accuracy_table(dts=(0.01,), work_dir=tmp_path)  # the full 4 s at the coarse dt
    check_published(coarse["rows"], acc.markdown, "mechanical", lambda r: (*acc.KEYS, "max_abs_g"))

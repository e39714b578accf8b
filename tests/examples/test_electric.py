"""The electrical node (examples/electric) against its monolithic full-knowledge references.

    scalar form: i_s ─▶ node ─┬─ L1, L2, L3 (inductive; L3 ends in a diode-like conductance ‖ C)
                              z = v, g = i1 + i2 + i3 - i_s (index 2)
    vector form: i_s ─▶ node ─┬─ C1 (leak), C2 (diode-like), C3 (R_s + C): decide v
                              └─ L (receives v_C1)
                              z = (i_C1, i_C2, i_C3); rows v1 = v2 (2), v1 = v3 (1), Kirchhoff (1)

The reference reduces the index by hand (examples/electric/accuracy.py); the bounds are about a factor
three around what was observed (README), the orders those of a first-order coupling.
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.config import load_system

from .conftest import check_published, load_example

acc = load_example("electric")


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return acc.accuracy_table(work_dir=tmp_path_factory.mktemp("electric"))


def rows(table, form):
    return {r["dt"]: r for r in table["rows"] if r["form"] == form}


def test_the_system_files_start_consistent():
    scalar = acc.ScalarReference()
    assert scalar.consistency() == pytest.approx(0.0, abs=1e-15)  # sum of the branch currents = i_s(0)
    z0 = load_system(acc.SCALAR).config.junctions[0].initial
    sol = scalar.solve(0.1)
    assert z0 == pytest.approx(float(scalar.columns(sol)(np.array([0.0]))["z.node"][0]), abs=1e-12)
    vector = acc.VectorReference()
    bonds = {b.subsystem: b.initial for b in load_system(acc.VECTOR).config.junctions[0].bonds}
    for name, current in vector.initial_z().items():
        assert bonds[name] == pytest.approx(current, abs=1e-12)


def test_references_hold_the_constraint(table):
    assert table["reference"]["scalar"]["max_abs_g"] < 1e-8
    assert table["reference"]["scalar"]["status"] == 0 and table["reference"]["vector"]["status"] == 0


def test_every_run_completed_with_the_compiled_indices(table):
    for r in table["rows"]:
        assert r["status"] == "completed", r
        # "converged" means |g| < tol = 1e-2 on the second half: the scalar form's O(lambda dt) constraint
        # error is 3.5e-2 at dt = 0.1
        assert r["converged"] == (r["dt"] == 0.01 or r["form"] == "vector"), r
    assert {r["form"]: r["index"] for r in table["rows"]} == {
        "scalar": {"node_sum": 2}, "vector": {"node_eq_C2": 2, "node_eq_C3": 1, "node_sum": 1}}


def test_scalar_form_is_first_order(table):
    r = rows(table, "scalar")
    assert 5e-3 < r[0.1]["z.node"] < 5e-2 and 5e-4 < r[0.01]["z.node"] < 5e-3
    for key in acc.KEYS["scalar"]:
        assert r[0.01][key] < 3e-3
        assert 0.9 < r[0.01][f"order {key}"] < 1.2
    # the constraint error is the O(lambda dt) lag of the sliding surface
    assert 1e-3 < r[0.01]["max_abs_g"] < 1e-2 and 0.9 < r[0.01]["order max_abs_g"] < 1.1


def test_vector_form_is_first_order(table):
    r = rows(table, "vector")
    for key in acc.KEYS["vector"]:
        assert r[0.01][key] < 4e-3
        assert 0.9 < r[0.01][f"order {key}"] < 1.2
    assert 1e-4 < r[0.01]["max_abs_g"] < 1e-3


def test_the_committed_json_and_the_readme_hold_these_numbers(table):
    check_published(table["rows"], acc.markdown, "electric", lambda r: (*acc.KEYS[r["form"]], "max_abs_g"))

"""The evaporator branch of the paper's Fig. 2 (examples/refrigeration) against the monolithic
full-knowledge reference, in the vector form (two boundary variables) and the paper's reduced form.

    condenser ─┬─ orifice ─ evaporator A ─┐
               └─ orifice ─ evaporator B ─┴─ merge ─ suction line ─ accumulator ─ compressor
    common pressure at the merge; mdot_A + mdot_B = mdot_line

The test covers the first 20 s (the README's table covers the 40 s pull-down).
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.config import load_system

from .conftest import check_published, load_example

acc = load_example("refrigeration")


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return acc.accuracy_table(t_end=20.0, work_dir=tmp_path_factory.mktemp("refrigeration"))


def test_the_system_files_start_consistent():
    zA, zB = acc.Reference().initial_z()
    for path in (acc.VECTOR, acc.REDUCED):
        bonds = {b.subsystem: b.initial for b in load_system(path).config.junctions[0].bonds}
        assert bonds["A"] == pytest.approx(zA, abs=1e-12)
        if path == acc.VECTOR:
            assert bonds["B"] == pytest.approx(zB, abs=1e-12)


def test_the_pull_down_is_physical():
    ref = acc.Reference()
    at = ref.columns(ref.solve(40.0))
    t = np.linspace(0, 40, 81)
    c = at(t)
    assert c["A.p"][0] == 3.5 and 1.9 < c["A.p"][-1] < 2.0  # the compressor pulls the pressure down
    assert -13 < acc.t_sat(c["A.p"][-1]) < -11
    assert np.all(c["z.merge_A"][5:] > c["z.merge_B"][5:])  # the warmer room boils more refrigerant
    np.testing.assert_allclose(c["z.merge_A"] + c["z.merge_B"], c["line.mdot"], atol=1e-9)


def test_both_forms_complete_with_their_compiled_structure(table):
    for r in table["rows"]:
        assert r["status"] == "completed" and r["converged"], r
        assert r["index"] == ({"merge_eq_B": 2, "merge_sum": 1} if r["form"] == "vector" else {"merge_eq_B": 2})
    trips = {r["form"]: r["round_trips_per_step"] for r in table["rows"]}
    assert trips["vector"] < 1.05  # window z-queries: one round trip per step
    assert trips["reduced"] < 1.05  # B's input also holds line.mdot: its window spans that output too


def test_first_order_after_the_start_up(table):
    for form in ("vector", "reduced"):
        _, fine = (r for r in table["rows"] if r["form"] == form)
        assert fine["A.p"] < 2e-2 and fine["late A.p"] < 3e-4 and fine["late line.mdot"] < 2e-3
        assert 1.0 < fine["order A.p"] < 1.3 and 1.0 < fine["order late A.p"] < 1.8
        assert fine["max_abs_g"] < 2e-4


def test_the_reduced_form_is_the_vector_form(tmp_path):
    _, a = acc.compare.run(acc.VECTOR, ["run.t_end=5.0"], tmp_path / "v")
    _, b = acc.compare.run(acc.REDUCED, ["run.t_end=5.0"], tmp_path / "r")
    for key in ("z.merge_A", "A.p", "B.p", "line.mdot", "g.merge_eq_B"):
        np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9, err_msg=key)


def test_the_committed_json_and_the_readme_hold_these_numbers(tmp_path):
    coarse = acc.accuracy_table(dts=(0.1,), work_dir=tmp_path)  # the full 40 s at the coarse dt
    check_published(coarse["rows"], acc.markdown, "refrigeration",
                    lambda r: (*acc.KEYS[r["form"]], "max_abs_g"))

"""Accuracy of the co-simulated paper example against a monolithic full-knowledge solution.

The reference solver and the co-simulation runs live in examples/paper/accuracy.py (which prints the
table of examples/paper/README.md); this module imports it and asserts the orders and ratios observed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ..conftest import PAPER, load_script

acc = load_script(PAPER / "accuracy.py", "paper_accuracy")
FCTS = ("atan", "linear")


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """Euler and Heun for both fct at dt = 0.1 and 0.01; RK4 too for atan (about 15 s in all)."""
    work = tmp_path_factory.mktemp("accuracy")
    t_atan = acc.accuracy_table(("atan",), (0.1, 0.01), ("euler", "heun", "rk4"), work_dir=work / "atan")
    t_lin = acc.accuracy_table(("linear",), (0.1, 0.01), ("euler", "heun"), work_dir=work / "linear")
    return {"reference": {**t_atan["reference"], **t_lin["reference"]},
            "rows": t_atan["rows"] + t_lin["rows"], "orders": t_atan["orders"] + t_lin["orders"]}


def test_consistent_initial_z():
    x0 = [*acc.XA0, *acc.XB0]
    assert acc.algebraic_z(x0, "linear") == pytest.approx(-0.5, abs=1e-15)
    z = acc.algebraic_z(x0, "atan")
    assert math.atan(z) + z == pytest.approx(-1.0, abs=1e-14)
    assert z == pytest.approx(-0.520269, abs=1e-6)


def test_reference_keeps_the_constraint(table):
    # the index-reduced reference enforces g'' = 0 only; g and g' stay at their initial 0 to solver accuracy
    for fct in FCTS:
        assert table["reference"][fct]["max_abs_g"] < 1e-8


def test_every_run_completed(table):
    assert len(table["rows"]) == 10
    for r in table["rows"]:
        assert r["status"] == "completed", r
        assert r["steps"] == round(acc.T_END / r["dt"])


def test_euler_cosimulation_is_explicit_euler_on_the_reduced_system(table):
    # With Euler in both subsystems, g and g' stay exactly 0 on the grid, s = 0 is yA'' + yB'' = 0, and the
    # coupled scheme is explicit Euler on x' = f(x, z(x)) to round-off.
    for fct in FCTS:
        for dt in (0.1, 0.01):
            assert table["reference"][fct][f"euler_identity_dt{dt:g}"] < 1e-12
    for r in table["rows"]:
        if r["integrator"] == "euler":
            assert r["max_abs_g"] < 1e-14


@pytest.mark.parametrize("fct", FCTS)
def test_euler_is_first_order(table, fct):
    e1, e2 = (acc.error_of(table, fct, dt, "euler") for dt in (0.1, 0.01))
    assert 0.1 < e1 < 0.3 and 0.01 < e2 < 0.03
    for key in ("Ay", "By", "z"):
        assert 0.9 < acc.order_of(table, fct, "euler", key) < 1.2


@pytest.mark.parametrize("fct", FCTS)
def test_heun_is_first_order_too_but_much_more_accurate(table, fct):
    for dt in (0.1, 0.01):
        euler, heun = acc.error_of(table, fct, dt, "euler"), acc.error_of(table, fct, dt, "heun")
        assert euler / heun > 10.0  # observed 15 at dt = 0.1, 18-19 at dt = 0.01
    # second-order subsystems, first-order coupling: the zero-order hold on z caps the order at 1
    assert 0.9 < acc.order_of(table, fct, "heun", "Ay") < 1.3
    assert 0.9 < acc.order_of(table, fct, "heun", "z") < 1.2
    # z is the least accurate: its error is about 6x that of A.y, set by the start-up transient
    assert acc.error_of(table, fct, 0.01, "heun", "z") > 3 * acc.error_of(table, fct, 0.01, "heun")


def test_heun_constraint_drift_is_first_order(table):
    # unlike Euler, Heun's corrector sees the held z at the new state: g leaves 0 by O(dt)
    for fct in FCTS:
        g1, g2 = (next(r["max_abs_g"] for r in table["rows"]
                       if r["fct"] == fct and r["dt"] == dt and r["integrator"] == "heun") for dt in (0.1, 0.01))
        assert 5e-3 < g1 < 5e-2
        assert 0.8 < math.log10(g1 / g2) < 1.2


def test_rk4_gains_nothing_over_heun(table):
    # the error left with Heun is the coupling error: a fourth-order integrator does not reduce it
    for key in ("Ay", "By", "z"):
        heun, rk4 = (acc.error_of(table, "atan", 0.01, integ, key) for integ in ("heun", "rk4"))
        assert 0.8 < rk4 / heun < 1.25
    assert 0.9 < acc.order_of(table, "atan", "rk4", "Ay") < 1.1


def test_markdown_lists_every_run(table):
    text = acc.markdown(table)
    lines = text.splitlines()
    assert len(lines) == 2 + len(table["rows"])
    assert lines[0].startswith("| fct | dt | integrator | max err A.y |")
    assert sum("| euler |" in ln for ln in lines) == 4
    values = [float(ln.split("|")[4]) for ln in lines[2:]]
    assert np.allclose(values, [r["err_Ay"] for r in table["rows"]], rtol=1e-2)

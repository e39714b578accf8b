"""The coupling forms (coordinator.coupling = hold, extrapolate, iterate) on the junction examples: reduced
versions of the coupling tables of examples/{electric,mechanical,refrigeration}/accuracy.py (two dts, a few
forms). What was observed over three dts is in each README ("Coupling forms"); the bounds here leave a
margin of about a factor two on errors and a few tenths on orders.

hold is first order whatever the integrator; extrapolate 1 and iterate 1 are second order; rk4 + iterate 2
approaches third order; iterate settles in a few passes per step at these dts.
"""

from __future__ import annotations

import pytest

from .conftest import load_example

RK4_HOLD, RK4_EXTRAPOLATE, RK4_ITERATE1, RK4_ITERATE2 = (
    ("rk4", "hold", 0), ("rk4", "extrapolate", 1), ("rk4", "iterate", 1), ("rk4", "iterate", 2))
HEUN_ITERATE2 = ("heun", "iterate", 2)


def by_form(table):
    """{(integrator, coupling, order): {dt: row}}."""
    out: dict = {}
    for r in table["rows"]:
        out.setdefault((r["integrator"], r["coupling"], r["order"]), {})[r["dt"]] = r
    return out


def completed(table, unsettled_ok=()):
    for r in table["rows"]:
        assert r["status"] == "completed", r
        if (r["integrator"], r["coupling"], r["order"], r["dt"]) not in unsettled_ok:
            assert r["unconverged_steps"] == 0, r


def test_electric_node(tmp_path):
    acc = load_example("electric")
    scalar = acc.coupling_table("scalar", dts=(0.1, 0.05), work_dir=tmp_path,
                                forms=(RK4_HOLD, RK4_EXTRAPOLATE, RK4_ITERATE2, HEUN_ITERATE2))
    completed(scalar)
    f = by_form(scalar)
    assert 0.9 < f[RK4_HOLD][0.1]["observed_order"] < 1.2  # observed 1.06
    assert f[RK4_EXTRAPOLATE][0.1]["observed_order"] > 1.8  # 2.02
    # iterate 2: 2.72 over the whole run (its largest error is the first step's), 2.98 late
    assert f[RK4_ITERATE2][0.1]["observed_order"] > 2.4 and f[RK4_ITERATE2][0.1]["late_order"] > 2.7
    assert f[RK4_ITERATE2][0.05]["err"] < f[RK4_HOLD][0.05]["err"] / 50  # observed: / 172
    # with heun the integrator's own error is the limit: iterate 2 within a factor 3 of monolithic heun (1.7-2.1)
    assert f[HEUN_ITERATE2][0.05]["ratio"] < 3.0
    for key in (RK4_HOLD, RK4_EXTRAPOLATE):
        assert all(r["passes_per_step"] == 1.0 for r in f[key].values())
    assert all(r["passes_per_step"] <= 4.0 for r in f[RK4_ITERATE2].values())  # observed 3.00

    vector = acc.coupling_table("vector", dts=(0.1, 0.05), forms=(RK4_HOLD, RK4_ITERATE2), work_dir=tmp_path)
    completed(vector)
    f = by_form(vector)
    assert 0.9 < f[RK4_HOLD][0.1]["observed_order"] < 1.2  # 1.01
    assert f[RK4_ITERATE2][0.1]["observed_order"] > 2.6  # 2.90
    # three boundary variables and the ordinary link to L: more passes than the scalar form (6.08, 5.01)
    assert all(r["passes_per_step"] < 8.0 for r in f[RK4_ITERATE2].values())


def test_mechanical_holding(tmp_path):
    acc = load_example("mechanical")
    table = acc.coupling_table(dts=(0.01, 0.005), t_end=1.0, work_dir=tmp_path,
                               forms=(RK4_HOLD, RK4_EXTRAPOLATE, RK4_ITERATE2))
    completed(table)
    f = by_form(table)
    assert 0.6 < f[RK4_HOLD][0.01]["observed_order"] < 1.2  # observed 0.87 (first 1 s)
    assert f[RK4_EXTRAPOLATE][0.01]["observed_order"] > 1.5  # 1.83
    assert f[RK4_ITERATE2][0.01]["observed_order"] > 2.6  # 2.97
    assert f[RK4_ITERATE2][0.005]["err"] < f[RK4_HOLD][0.005]["err"] / 1000  # / 2800
    assert all(r["passes_per_step"] <= 4.5 for r in f[RK4_ITERATE2].values())  # 4.00
    assert all(r["passes_per_step"] == 1.0 for r in f[RK4_EXTRAPOLATE].values())


def test_refrigeration_branch(tmp_path):
    acc = load_example("refrigeration")
    forms = (RK4_HOLD, RK4_ITERATE1, RK4_ITERATE2)
    vector = acc.coupling_table("vector", dts=(0.1, 0.05), t_end=5.0, forms=forms, work_dir=tmp_path)
    # at the file's dt = 0.1 iterate keeps the first step unsettled after coupling_max_passes
    completed(vector, unsettled_ok={(*RK4_ITERATE1, 0.1), (*RK4_ITERATE2, 0.1)})
    f = by_form(vector)
    assert 1.0 < f[RK4_HOLD][0.1]["observed_order"] < 1.5  # 1.24 (the start-up's error, first 5 s)
    assert f[RK4_ITERATE1][0.1]["observed_order"] > 1.5  # 1.84
    assert f[RK4_ITERATE2][0.1]["observed_order"] > 2.1  # 2.43
    assert f[RK4_ITERATE2][0.05]["err"] < f[RK4_HOLD][0.05]["err"] / 20  # / 49
    assert all(f[k][0.1]["unconverged_steps"] <= 2 for k in (RK4_ITERATE1, RK4_ITERATE2))  # 1: the first step
    # more passes at this dt (7.0 and 6.0 for iterate 1, 6.1 and 4.9 for iterate 2), fewer at finer dts
    assert all(r["passes_per_step"] < 8.0 for k in (RK4_ITERATE1, RK4_ITERATE2) for r in f[k].values())
    assert f[RK4_ITERATE2][0.05]["passes_per_step"] < 6.0

    # the reduced form (one boundary variable) is the same scheme: the same errors, to the iteration's tolerance
    reduced = acc.coupling_table("reduced", dts=(0.05,), t_end=5.0, forms=(RK4_ITERATE2,), work_dir=tmp_path)
    completed(reduced)
    assert reduced["rows"][0]["err"] == pytest.approx(f[RK4_ITERATE2][0.05]["err"], rel=1e-5)

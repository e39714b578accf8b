"""Vector (MIMO) coordination through junctions: the p x p Jacobian, direction-preserving saturation in
the loop, constraints of mixed index, analytic and finite-difference Jacobian columns side by side.

The saturation test uses static elements (y = a + b u, relative order 0, no state), so that s at
(x_(k+1), z_k) is the s recorded at step k - 1 and every update is visible in results.csv::

    src (1 A) --▶ node ◀-- P1: v = 10 + i1        z = (i1, i2), J = [[1, -1], [1, 1]]
                       ◀-- P2: v = -10 + i2        g = (v1 - v2, i1 + i2 - 1)
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.runtime.local import memory_coordinator, run_memory
from cosim_bus.runtime.preflight import check_initial_jacobian
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT
from . import systems as S

MODELS = (ROOT / "tests" / "junctions" / "models.py").as_posix()


def columns(path):
    header, rows = read_results(path / "results.csv")
    data = np.array(rows)
    return {h: data[:, i] for i, h in enumerate(header)}


def static(name: str, a: float, b: float) -> dict:
    return {"name": name, "source": S.LTI, "parameters": {"A": [[0.0]], "B": [[0.0]], "C": [[1.0]], "D": [[b]],
                                                           "x0": [a], "inputs": ["i"], "outputs": ["v"]}}


def static_node(**coordinator) -> dict:
    raw = S.system([S.sub("src", "CurrentSource", I1=0.0, order=0), static("P1", 10.0, 1.0),
                    static("P2", -10.0, 1.0)],
                   [S.node("n", S.bond("src", None, "i", sign=-1), S.bond("P1"), S.bond("P2"))])
    raw["run"].update(dt=0.1, t_end=3.0)
    raw["coordinator"].update(coordinator)
    return raw


def test_vector_saturation_keeps_the_direction_of_the_newton_step(tmp_path):
    summary = run_memory(S.as_file(static_node(n=1, eps0=1.0, zquery="exact")), tmp_path)
    assert summary.status == "completed" and summary.index == {"n_eq_P2": 1, "n_sum": 1}
    c = columns(tmp_path)
    z = np.column_stack([c["z.n_P1"], c["z.n_P2"]])
    s = np.column_stack([c["s.n_eq_P2"], c["s.n_sum"]])
    dz = np.abs(np.diff(z, axis=0)).max(axis=1)
    saturated = np.flatnonzero(np.isclose(dz, 1.0, rtol=0, atol=1e-12))
    assert len(saturated) >= 9  # the Newton step is 10.5 long: about ten clipped updates
    # each clipped update scales the whole step: s shrinks along its initial direction
    for k in saturated:
        cross = s[0, 0] * s[k + 1, 1] - s[0, 1] * s[k + 1, 0]
        assert abs(cross) < 1e-12 * np.abs(s[0]).max() ** 2
        assert np.linalg.norm(s[k + 1]) < np.linalg.norm(s[k])
    # a componentwise clip would have turned it: after the first step s = (18, -1), not 0.905 * (20, -1)
    assert s[1] == pytest.approx((1 - 1 / 10.5) * s[0], abs=1e-12)
    # and the iteration lands on the exact solution of the linear constraints
    assert z[-1] == pytest.approx([-9.5, 10.5], abs=1e-12)
    assert np.abs(s[-5:]).max() < 1e-12


def test_multirate_covers_the_same_distance_in_one_step(tmp_path):
    summary = run_memory(S.as_file(static_node(n=20, eps0=1.0, zquery="exact")), tmp_path)
    z = columns(tmp_path)
    assert (z["z.n_P1"][1], z["z.n_P2"][1]) == pytest.approx((-9.5, 10.5), abs=1e-12)
    assert summary.converged


def test_the_p_by_p_jacobian_at_the_initial_point():
    co = memory_coordinator(S.as_file(S.vector_node()))
    co.handshake()
    J = check_initial_jacobian(co)
    lam, R_s = 0.2, 0.5
    # rows: v1 = v2 (index 2: lambda (v1' - v2')), v1 = v3 (index 1: v3 = v_c3 + R_s i3), Kirchhoff
    expected = [[lam / 1.0, -lam / 0.5, 0.0], [0.0, 0.0, -R_s], [1.0, 1.0, 1.0]]
    np.testing.assert_allclose(J, expected, rtol=0, atol=1e-12)


def test_finite_differences_give_the_analytic_jacobian():
    co = memory_coordinator(S.as_file(S.vector_node(), "coordinator.jacobian=fd"))
    plan = co.handshake()
    assert not any(sp.analytic for sp in plan.subsystems)
    co_a = memory_coordinator(S.as_file(S.vector_node()))
    co_a.handshake()
    np.testing.assert_allclose(check_initial_jacobian(co), check_initial_jacobian(co_a), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("zquery", ["exact", "window"])
def test_analytic_and_differenced_subsystems_side_by_side(zquery, tmp_path):
    """C2 offers no analytic Jacobian, the others do: the run matches the all-analytic one."""
    mixed = S.vector_node()
    mixed["subsystem"][2]["source"] = f"{MODELS}:CapacitiveNoJacobian"
    co = memory_coordinator(S.as_file(mixed))
    plan = co.handshake()
    assert {sp.name: sp.analytic for sp in plan.subsystems} == {
        "src": True, "C1": True, "C2": False, "C3": True, "L": True}
    assert plan.subsystems[2].fd_columns == (1,)  # differenced along its own boundary variable only
    over = ("run.t_end=2.0", f"coordinator.zquery={zquery}")
    a = run_memory(S.as_file(mixed, *over), tmp_path / "mixed")
    b = run_memory(S.as_file(S.vector_node(), *over), tmp_path / "analytic")
    assert a.status == b.status == "completed"
    ca, cb = columns(tmp_path / "mixed"), columns(tmp_path / "analytic")
    for key in ("z.n_C1", "z.n_C2", "z.n_C3", "C1.v", "L.i"):
        np.testing.assert_allclose(ca[key], cb[key], rtol=0, atol=1e-7)


def test_mixed_index_rows_all_reach_s_zero(tmp_path):
    summary = run_memory(S.as_file(S.vector_node(), "run.t_end=2.0"), tmp_path)
    assert summary.index == {"n_eq_C2": 2, "n_eq_C3": 1, "n_sum": 1}
    c = columns(tmp_path)
    for row in ("n_eq_C2", "n_eq_C3", "n_sum"):
        assert np.abs(c[f"s.{row}"][1:]).max() < 1e-12  # consistent start, n = 5: s at round-off
    # the index-1 rows hold exactly; the index-2 row is held through s = g + lambda g' = 0
    assert np.abs(c["g.n_eq_C3"]).max() < 1e-12 and np.abs(c["g.n_sum"]).max() < 1e-12
    assert 1e-6 < np.abs(c["g.n_eq_C2"]).max() < 1e-3


def test_window_and_exact_queries_agree_on_a_vector_junction(tmp_path):
    over = ("run.t_end=2.0",)
    run_memory(S.as_file(S.vector_node(), *over, "coordinator.zquery=exact"), tmp_path / "exact")
    run_memory(S.as_file(S.vector_node(), *over, "coordinator.zquery=window"), tmp_path / "window")
    a, b = columns(tmp_path / "exact"), columns(tmp_path / "window")
    for key in a:
        if key != "remnant":
            np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-9, err_msg=key)

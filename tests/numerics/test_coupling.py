"""The coupling kernel: Taylor derivatives of the polynomial through past values, and the fixed point of an
iterated step (analytic problems, explicit tolerances)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim_bus.numerics.coupling import FixedPoint, evaluate, taylor


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=1, max_size=5), st.floats(0.01, 2.0))
def test_taylor_reproduces_a_polynomial_of_its_degree(coeffs, dt):
    # w(t) = sum c_j t^j through points at t_k + tau dt: the derivatives at t_k are j! c_j (t_k = 0)
    k = len(coeffs)
    taus = [1.0, *(-float(i) for i in range(k - 1))]  # the iterate form's points: the next, this and past

    def w(t):
        return sum(c * t**j for j, c in enumerate(coeffs))

    values = np.array([[w(tau * dt)] for tau in taus])
    D = taylor(taus, values, dt)
    assert D.shape == (k - 1, 1)
    for j in range(1, k):
        want = math.factorial(j) * coeffs[j]
        assert D[j - 1, 0] == pytest.approx(want, abs=1e-7 * (1 + abs(want)) / dt ** (j - 1))
    # and the polynomial at t_k + dt is the next value
    assert evaluate(np.array([w(0.0)]), D, dt)[0] == pytest.approx(w(dt), abs=1e-9)


def test_taylor_of_one_point_is_held_and_mismatches_are_refused():
    assert taylor([0.0], np.array([[1.0, 2.0]]), 0.1).shape == (0, 2)
    with pytest.raises(ValueError, match="one row of values per time"):
        taylor([0.0, -1.0], np.array([[1.0]]), 0.1)


def test_linear_extrapolation_through_the_last_two_values():
    D = taylor([0.0, -1.0], np.array([[3.0], [1.0]]), 0.5)  # w went from 1 to 3 in one step of 0.5 s
    np.testing.assert_allclose(D, [[4.0]], rtol=1e-15)


def _solve(G, v0, fp, max_passes=30):
    v, passes = np.asarray(v0, dtype=float), 0
    while passes < max_passes:
        gv = G(v)
        passes += 1
        if fp.converged(v, gv):
            return gv, passes
        v = fp.next(v, gv)
    return v, passes


def test_secant_solves_a_slow_scalar_contraction_in_few_passes():
    # G(v) = 0.9 v + 1: plain iteration needs ~200 passes for 1e-9; the secant is exact on a linear map
    def G(v):
        return 0.9 * v + 1.0

    fp = FixedPoint(np.array([0.0]), 1e-9, memory=1, reach=100.0)
    v, passes = _solve(G, [0.0], fp)
    assert v[0] == pytest.approx(10.0, abs=1e-8)
    assert passes <= 4 and fp.accelerated >= 1


def test_anderson_solves_a_coupled_linear_contraction():
    A = np.array([[0.5, 0.3], [-0.2, 0.6]])
    b = np.array([1.0, -2.0])

    def G(v):
        return A @ v + b

    fp = FixedPoint(np.zeros(2), 1e-10, memory=2, reach=100.0)
    v, passes = _solve(G, [0.0, 0.0], fp)
    np.testing.assert_allclose(v, np.linalg.solve(np.eye(2) - A, b), atol=1e-9)
    assert passes <= 6


def test_a_step_longer_than_reach_falls_back_to_the_plain_step():
    # G' = 0.999: the secant step is 1000 plain steps long, beyond reach = 8
    fp = FixedPoint(np.array([0.0]), 1e-12, memory=1, reach=8.0)
    fp.next(np.array([0.0]), np.array([1.0]))
    nxt = fp.next(np.array([1.0]), np.array([1.999]))
    assert nxt[0] == pytest.approx(1.999) and fp.accelerated == 0


def test_a_residual_that_blew_up_drops_the_history():
    fp = FixedPoint(np.array([0.0]), 1e-12, memory=1, reach=100.0, blowup=5.0)
    fp.next(np.array([0.0]), np.array([1.0]))  # residual 1
    nxt = fp.next(np.array([1.0]), np.array([7.0]))  # residual 6: a blow-up, so no secant through the two
    assert nxt[0] == 7.0 and fp.accelerated == 0


def test_an_overshooting_plain_step_is_extrapolated_over():
    # G(v) = -1.2 v + 2.2 (fixed point 1): the plain step diverges in an oscillation, the secant converges
    def G(v):
        return -1.2 * v + 2.2

    fp = FixedPoint(np.array([0.0]), 1e-10, memory=1, reach=100.0)
    v, passes = _solve(G, [0.0], fp)
    assert v[0] == pytest.approx(1.0, abs=1e-9) and passes <= 4


def test_convergence_is_relative_to_the_size_of_each_unknown():
    fp = FixedPoint(np.array([1e6, 0.0]), 1e-9)
    assert fp.converged(np.array([1e6, 0.0]), np.array([1e6 + 5e-4, 5e-10]))
    assert not fp.converged(np.array([1e6, 0.0]), np.array([1e6, 5e-9]))

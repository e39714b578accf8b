"""Constraints, DAE index and the sliding variable (docs/algorithm.md §2-3), checked against hand-worked values.

The derivative vector ``d`` stacks y_j, y_j', ..., y_j^(q_j-1) output by output; ``T`` holds the top
derivatives y_j^(q_j). The maps must reproduce s = sum_k C(r-1, k) lambda^k g^(k) exactly.
"""

from __future__ import annotations

from math import comb

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from cosim_bus.numerics import build_constraint_maps, dae_index, derivative_offsets, sliding_weights

RTOL = 1e-14
ATOL = 1e-14


# -- sliding weights ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("r", "lam", "expected"),
    [
        (1, 0.5, [1.0]),
        (2, 0.5, [1.0, 0.5]),
        (3, 0.5, [1.0, 1.0, 0.25]),
        (3, 0.1, [1.0, 0.2, 0.01]),
        (4, 0.5, [1.0, 1.5, 0.75, 0.125]),
        (5, 2.0, [1.0, 8.0, 24.0, 32.0, 16.0]),
    ],
)
def test_sliding_weights_by_hand(r, lam, expected):
    assert_allclose(sliding_weights(r, lam), expected, rtol=RTOL, atol=0)


@pytest.mark.parametrize("r", range(1, 9))
@pytest.mark.parametrize("lam", [0.1, 0.5, 1.0, 3.7])
def test_sliding_weights_are_binomial(r, lam):
    w = sliding_weights(r, lam)
    assert w.shape == (r,)
    assert_allclose(w, [comb(r - 1, k) * lam**k for k in range(r)], rtol=RTOL, atol=0)
    # (lambda x + 1)^(r-1) at x = 1 is the sum of the weights
    assert_allclose(w.sum(), (lam + 1.0) ** (r - 1), rtol=1e-13, atol=0)


@pytest.mark.parametrize("r", [0, -1])
def test_sliding_weights_refuse_index_below_one(r):
    with pytest.raises(ValueError, match="index r must be >= 1"):
        sliding_weights(r, 0.5)


# -- index ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("explicit_z", "orders", "expected"),
    [
        (True, [], 1),
        (True, [2, 2], 1),  # an explicit z term wins over any output
        (True, [0], 1),
        (False, [2, 2], 3),
        (False, [1, 3], 2),
        (False, [0, 5], 1),
        (False, [4], 5),
    ],
)
def test_dae_index(explicit_z, orders, expected):
    assert dae_index(explicit_z, orders) == expected


def test_dae_index_without_any_z_dependence_is_an_error():
    with pytest.raises(ValueError, match="no boundary variable"):
        dae_index(False, [])


def test_derivative_offsets():
    assert_array_equal(derivative_offsets([2, 0, 3, 1]), [0, 2, 2, 5, 6])
    assert_array_equal(derivative_offsets([]), [0])


# -- constraint maps, worked by hand ----------------------------------------------------------------
def test_index3_two_outputs_of_order_two():
    """g = 0.5 + yA - 2 yB, qA = qB = 2, lambda = 0.3: r = 3, w = (1, 0.6, 0.09).

    d = (yA, yA', yB, yB'); s = g + 0.6 g' + 0.09 g'' with g'' = yA'' - 2 yB'' (the top values).
    """
    maps = build_constraint_maps(b0=[0.5], B=[[1.0, -2.0]], C=[[0.0]], orders=[2, 2], driven=[True, True],
                                 lam=0.3)
    assert_array_equal(maps.index, [3])
    assert_allclose(maps.s0, [0.5], rtol=0, atol=0)
    assert_allclose(maps.Sd, [[1.0, 0.6, -2.0, -1.2]], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.St, [[0.09, -0.18]], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.Sz, [[0.0]], rtol=0, atol=0)
    assert_allclose(maps.g0, [0.5], rtol=0, atol=0)
    assert_allclose(maps.Gd, [[1.0, 0.0, -2.0, 0.0]], rtol=0, atol=0)
    assert_allclose(maps.Gt, [[0.0, 0.0]], rtol=0, atol=0)
    assert_allclose(maps.Gz, [[0.0]], rtol=0, atol=0)

    # yA = 1, yA' = 2, yA'' = 3; yB = -1, yB' = 0.5, yB'' = 4
    d, T, z = np.array([1.0, 2.0, -1.0, 0.5]), np.array([3.0, 4.0]), np.array([7.0])
    g, g1, g2 = 0.5 + 1.0 + 2.0, 2.0 - 1.0, 3.0 - 8.0
    assert_allclose(maps.g(d, T, z), [g], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.s(d, T, z), [g + 0.6 * g1 + 0.09 * g2], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.s_free(d), [g + 0.6 * g1], rtol=RTOL, atol=ATOL)
    # J = St dT/dz: yA'' responds to z with slope 2, yB'' with slope -1
    assert_allclose(maps.jacobian(np.array([[2.0], [-1.0]])), [[0.09 * 2.0 + 0.18]], rtol=RTOL, atol=ATOL)


def test_mixed_index_two_and_one_with_explicit_z():
    """Outputs A.y (q=1), B.y (q=1), C.y (q=2); boundary variables z1, z2; lambda = 0.4.

    g1 = yA - yB + 3 yC:          index 1 + min(1, 1, 2) = 2, w = (1, 0.4). C.y has q = 2 > r - 1 = 1, so
                                  both its terms (yC and 0.4 * 3 yC') are z-free.
    g2 = 1.5 + yA - z1 + 2 z2:    explicit z, index 1, w = (1). yA (q = 1 > 0) enters as a z-free term.

    d = (yA, yB, yC, yC'), T = (yA', yB', yC'').
    """
    maps = build_constraint_maps(
        b0=[0.0, 1.5],
        B=[[1.0, -1.0, 3.0], [1.0, 0.0, 0.0]],
        C=[[0.0, 0.0], [-1.0, 2.0]],
        orders=[1, 1, 2],
        driven=[True, True, True],
        lam=0.4,
    )
    assert_array_equal(maps.index, [2, 1])
    assert_allclose(maps.s0, [0.0, 1.5], rtol=0, atol=0)
    assert_allclose(maps.Sd, [[1.0, -1.0, 3.0, 1.2], [1.0, 0.0, 0.0, 0.0]], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.St, [[0.4, -0.4, 0.0], [0.0, 0.0, 0.0]], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.Sz, [[0.0, 0.0], [-1.0, 2.0]], rtol=0, atol=0)
    assert_allclose(maps.Gd, [[1.0, -1.0, 3.0, 0.0], [1.0, 0.0, 0.0, 0.0]], rtol=0, atol=0)
    assert_allclose(maps.Gt, np.zeros((2, 3)), rtol=0, atol=0)
    assert_allclose(maps.Gz, [[0.0, 0.0], [-1.0, 2.0]], rtol=0, atol=0)

    # yA = 2, yA' = -1; yB = 0.5, yB' = 3; yC = 1, yC' = 4, yC'' = 100 (must not matter)
    d, T, z = np.array([2.0, 0.5, 1.0, 4.0]), np.array([-1.0, 3.0, 100.0]), np.array([0.25, -2.0])
    g1, g1_dot = 2.0 - 0.5 + 3.0, -1.0 - 3.0 + 12.0
    g2 = 1.5 + 2.0 - 0.25 - 4.0
    assert_allclose(maps.g(d, T, z), [g1, g2], rtol=RTOL, atol=ATOL)
    assert_allclose(maps.s(d, T, z), [g1 + 0.4 * g1_dot, g2], rtol=RTOL, atol=ATOL)
    # the explicit z terms are in J even when no top value responds to z
    assert_allclose(maps.jacobian(np.zeros((3, 2))), [[0.0, 0.0], [-1.0, 2.0]], rtol=0, atol=0)


def test_output_of_order_zero_is_a_top_value_in_g():
    """An index-1 constraint on an output of order 0: y itself is the top value (it depends on z)."""
    maps = build_constraint_maps(b0=[0.0], B=[[2.0]], C=[[0.0]], orders=[0], driven=[True], lam=0.5)
    assert_array_equal(maps.index, [1])
    assert maps.Sd.shape == (1, 0) and maps.Gd.shape == (1, 0)
    assert_allclose(maps.St, [[2.0]], rtol=0, atol=0)
    assert_allclose(maps.Gt, [[2.0]], rtol=0, atol=0)


def test_undriven_outputs_do_not_set_the_index():
    """Only outputs of subsystems that take a boundary input set the index (docs/algorithm.md §2)."""
    # driven q = 2 and an undriven q = 1: the index is 3, not 2, so the q = 1 output cannot be served
    with pytest.raises(ValueError, match="of index 3 uses output 1 of order 1 < 2"):
        build_constraint_maps(b0=[0.0], B=[[1.0, 1.0]], C=[[0.0]], orders=[2, 1], driven=[True, False],
                              lam=0.5)
    # the same outputs, both driven: index 2
    maps = build_constraint_maps(b0=[0.0], B=[[1.0, 1.0]], C=[[0.0]], orders=[2, 1], driven=[True, True],
                                 lam=0.5)
    assert_array_equal(maps.index, [2])
    # an undriven output of higher order only adds z-free terms: y, 2 lambda y', lambda^2 y''
    maps = build_constraint_maps(b0=[0.0], B=[[1.0, 1.0, 1.0]], C=[[0.0]], orders=[2, 2, 3],
                                 driven=[True, True, False], lam=0.5)
    assert_array_equal(maps.index, [3])
    assert_allclose(maps.Sd[0, 4:], [1.0, 1.0, 0.25], rtol=RTOL, atol=0)
    assert_allclose(maps.St, [[0.25, 0.25, 0.0]], rtol=RTOL, atol=0)


def test_output_of_order_below_index_minus_one_is_an_error():
    """Index 3 (from two driven q=2 outputs) needs y'' of every output; an undriven q=0 output has none."""
    with pytest.raises(ValueError, match=r"constraint 0 of index 3 uses output 2 of order 0 < 2"):
        build_constraint_maps(b0=[0.0], B=[[1.0, 1.0, 1.0]], C=[[0.0]], orders=[2, 2, 0],
                              driven=[True, True, False], lam=0.5)
    with pytest.raises(ValueError, match=r"order 1 < 2"):
        build_constraint_maps(b0=[0.0], B=[[1.0, 1.0]], C=[[0.0]], orders=[2, 1],
                              driven=[True, False], lam=0.5)


def test_constraint_without_boundary_dependence_is_an_error():
    with pytest.raises(ValueError, match="no boundary variable"):
        build_constraint_maps(b0=[0.0], B=[[1.0]], C=[[0.0]], orders=[1], driven=[False], lam=0.5)


def test_inconsistent_shapes_are_an_error():
    with pytest.raises(ValueError, match="inconsistent shapes"):
        build_constraint_maps(b0=[0.0], B=[[1.0, 1.0]], C=[[0.0]], orders=[1], driven=[True, True], lam=0.5)
    with pytest.raises(ValueError, match="inconsistent shapes"):
        build_constraint_maps(b0=[0.0, 1.0], B=[[1.0]], C=[[0.0]], orders=[1], driven=[True], lam=0.5)


# -- invariant: the maps reproduce the definition of s for any system ---------------------------------
@st.composite
def systems(draw):
    p = draw(st.integers(1, 3))
    m = draw(st.integers(1, 4))
    coef = st.floats(-3.0, 3.0, allow_nan=False).filter(lambda v: abs(v) > 1e-3)
    orders = draw(st.lists(st.integers(0, 4), min_size=m, max_size=m))
    B = np.zeros((p, m))
    C = np.zeros((p, p))
    for i in range(p):
        used = draw(st.lists(st.integers(0, m - 1), min_size=1, max_size=m, unique=True))
        explicit = draw(st.booleans())
        r = 1 if explicit else 1 + min(orders[j] for j in used)
        for j in used:
            if orders[j] >= r - 1:
                B[i, j] = draw(coef)
        if explicit or not np.any(B[i]):
            C[i, draw(st.integers(0, p - 1))] = draw(coef)
    b0 = np.array(draw(st.lists(coef, min_size=p, max_size=p)))
    lam = draw(st.floats(0.05, 3.0))
    return b0, B, C, orders, lam


@settings(max_examples=150, deadline=None)
@given(systems(), st.randoms(use_true_random=False))
def test_maps_match_the_definition_of_s(system, rnd):
    b0, B, C, orders, lam = system
    maps = build_constraint_maps(b0, B, C, orders, [True] * len(orders), lam)
    p, m = B.shape
    # derivatives Y[j][k] = y_j^(k) for k = 0..q_j (the last one is the top value)
    Y = [[rnd.uniform(-2.0, 2.0) for _ in range(q + 1)] for q in orders]
    z = np.array([rnd.uniform(-2.0, 2.0) for _ in range(p)])
    d = np.array([v for j, q in enumerate(orders) for v in Y[j][:q]])
    T = np.array([Y[j][q] for j, q in enumerate(orders)])
    for i in range(p):
        used = np.flatnonzero(B[i])
        r = 1 if np.any(C[i]) else 1 + min(orders[j] for j in used)
        assert maps.index[i] == r

        def g_k(k, i=i, used=used):
            return sum(B[i, j] * Y[j][k] for j in used)

        s_i = b0[i] + C[i] @ z + sum(comb(r - 1, k) * lam**k * g_k(k) for k in range(r))
        assert_allclose(maps.s(d, T, z)[i], s_i, rtol=1e-12, atol=1e-12)
        assert_allclose(maps.g(d, T, z)[i], b0[i] + C[i] @ z + g_k(0), rtol=1e-12, atol=1e-12)
    # s is affine in T with slope St, and St only touches outputs with q_j = r_i - 1
    for i in range(p):
        for j in range(m):
            if maps.St[i, j] != 0:
                assert orders[j] == maps.index[i] - 1

"""The control law (docs/algorithm.md §4): saturation, Newton direction, and the n fast iterations.

Linear oracles (s affine in z) have closed-form answers: with a large eps0 one Newton step lands on
s = 0; with a small eps0 every step is saturated along the same direction, so after n steps
z = z0 + n eps0 delta0 / ||delta0||_inf and s = s0 (1 - n eps0 / ||delta0||_inf). A nonlinear oracle
(s = tan z - c) leaves a remnant |J^-1 R| that is checked against its value worked by hand.

The last part runs the LTI supplier class of ``services/lti.py`` through the in-memory coordinator.
"""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from cosim_bus.config import SystemFile, load_system, parse_system
from cosim_bus.errors import DivergenceError, SingularJacobianError
from cosim_bus.numerics import (
    build_constraint_maps,
    fd_steps,
    multirate_update,
    multirate_update_scalar,
    newton_direction,
    saturate,
)
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import ROOT


# -- saturation ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("delta0", "eps0", "expected"),
    [
        (5.0, 1.0, 1.0),
        (-5.0, 1.0, -1.0),
        (0.3, 1.0, 0.3),
        (-0.3, 1.0, -0.3),
        (1.0, 1.0, 1.0),
        (0.0, 0.5, 0.0),
        (1e300, 0.15, 0.15),
        (-2.5, 2.0, -2.0),
    ],
)
def test_scalar_saturation_clips_to_eps0(delta0, eps0, expected):
    out = saturate(np.array([delta0]), eps0)
    assert out.shape == (1,)
    assert_allclose(out, [expected], rtol=1e-15, atol=0)


def test_saturation_returns_a_copy():
    delta0 = np.array([0.1, -0.2])
    out = saturate(delta0, 1.0)
    out[0] = 99.0
    assert delta0[0] == 0.1


def test_vector_saturation_keeps_the_direction():
    delta0 = np.array([3.0, -6.0, 1.5])
    out = saturate(delta0, 2.0)
    assert_allclose(out, [1.0, -2.0, 0.5], rtol=1e-15, atol=0)
    # a componentwise clip would give (2, -2, 1.5), which is not parallel to delta0
    assert not np.allclose(np.clip(delta0, -2.0, 2.0) / np.linalg.norm(np.clip(delta0, -2.0, 2.0)),
                           delta0 / np.linalg.norm(delta0))


@settings(max_examples=300, deadline=None)
@given(
    arrays(np.float64, st.integers(1, 6), elements=st.floats(-1e6, 1e6, allow_nan=False)),
    st.floats(1e-6, 1e3),
)
def test_saturation_invariants(delta0, eps0):
    out = saturate(delta0, eps0)
    peak = float(np.max(np.abs(delta0)))
    assert float(np.max(np.abs(out))) <= eps0 * (1 + 1e-15)
    if peak <= eps0:
        assert_allclose(out, delta0, rtol=0, atol=0)
    else:
        # the bound is hit exactly, and out = c delta0 with 0 < c < 1 (same direction, shorter)
        assert_allclose(np.max(np.abs(out)), eps0, rtol=1e-14, atol=0)
        c = eps0 / peak
        assert_allclose(out, c * delta0, rtol=1e-14, atol=1e-300)
        big = np.abs(delta0) > 1e-290  # away from underflow, the signs are kept
        assert np.all(np.sign(out[big]) == np.sign(delta0[big]))


# -- Newton direction ---------------------------------------------------------------------------------
def test_newton_direction_scalar_and_matrix():
    assert_allclose(newton_direction(np.array([[2.0]]), np.array([4.0])), [-2.0], rtol=1e-15, atol=0)
    J = np.array([[2.0, 1.0], [0.0, 4.0]])
    s = np.array([3.0, 8.0])
    delta0 = newton_direction(J, s)
    assert_allclose(J @ delta0, -s, rtol=1e-14, atol=1e-14)
    assert_allclose(delta0, [-0.5, -2.0], rtol=1e-14, atol=0)


@pytest.mark.parametrize(
    "J",
    [
        np.array([[0.0]]),
        np.zeros((2, 2)),
        np.array([[1.0, 2.0], [2.0, 4.0]]),  # rank 1
        np.array([[1.0, 1.0], [1.0, 1.0 + 1e-15]]),  # numerically singular (rcond ~ 1e-16)
        np.array([[math.nan]]),
        np.array([[math.inf]]),
        np.array([[1.0, 0.0], [0.0, math.nan]]),
        np.array([[1.0, -math.inf], [0.0, 1.0]]),
    ],
    ids=["zero-1x1", "zero-2x2", "rank-1", "near-singular", "nan-1x1", "inf-1x1", "nan-2x2", "inf-2x2"],
)
def test_newton_direction_refuses_singular_or_non_finite_J(J):
    s = np.ones(J.shape[0])
    with pytest.raises(SingularJacobianError):
        newton_direction(J, s)


def test_fd_steps():
    assert_allclose(fd_steps(np.array([0.0, 0.5, -3.0, 200.0]), 1e-6), [1e-6, 1e-6, 3e-6, 2e-4],
                    rtol=1e-15, atol=0)


# -- linear oracles -----------------------------------------------------------------------------------
class LinearSystem:
    """s(z) = maps.s(d, T0 + K z, z): the top values are affine in z, as for LTI subsystems."""

    def __init__(self, maps, d, T0, K):
        self.maps = maps
        self.d, self.T0, self.K = (np.asarray(v, dtype=float) for v in (d, T0, K))
        self.calls: list[tuple[np.ndarray, bool]] = []

    def s(self, z):
        return self.maps.s(self.d, self.T0 + self.K @ z, z)

    @property
    def J(self):
        return self.maps.jacobian(self.K)

    def oracle(self, z, jacobian):
        self.calls.append((np.array(z, copy=True), jacobian))
        return self.s(z), (self.J if jacobian else None)


def index2():
    """g = 0.2 + yA + yB with qA = qB = 1 (index 2), lambda = 0.5; yA' = -yA + z, yB' = -2 yB + 0.5 z."""
    maps = build_constraint_maps([0.2], [[1.0, 1.0]], [[0.0]], [1, 1], [True, True], 0.5)
    d = [1.0, 0.3]
    return LinearSystem(maps, d, T0=[-1.0, -0.6], K=[[1.0], [0.5]])


def index3():
    """g = yA + yB with qA = qB = 2 (index 3), lambda = 0.5; yA'' = -yA - yA' + z, yB'' = ... + 2 z."""
    maps = build_constraint_maps([0.0], [[1.0, 1.0]], [[0.0]], [2, 2], [True, True], 0.5)
    d = [1.0, 1.0, -0.5, 0.2]  # yA, yA', yB, yB'
    return LinearSystem(maps, d, T0=[-2.0, 0.4], K=[[1.0], [2.0]])


def mimo():
    """Two boundary variables: an index-3 constraint g1 = yA - yB and an index-1 g2 = yA + yB + z1 - z2."""
    maps = build_constraint_maps([0.0, 0.5], [[1.0, -1.0], [1.0, 1.0]], [[0.0, 0.0], [1.0, -1.0]], [2, 2],
                                 [True, True], 0.5)
    d = [1.0, 0.5, -1.0, 0.25]
    return LinearSystem(maps, d, T0=[0.3, -0.7], K=[[1.0, 0.5], [-0.5, 0.2]])


LINEAR = {"index2": index2, "index3": index3, "mimo": mimo}


@pytest.mark.parametrize("make", LINEAR.values(), ids=LINEAR.keys())
def test_linear_one_iteration_with_large_eps0_lands_on_s_zero(make):
    system = make()
    z0 = np.full(system.maps.index.size, 1.0)
    s0 = system.s(z0)
    assert np.max(np.abs(s0)) > 0.1  # the test means something
    res = multirate_update(z0, s0, system.J, system.oracle, n=1, eps0=1e3)
    assert_allclose(res.s, 0.0, rtol=0, atol=1e-12)
    assert_allclose(res.z, z0 - np.linalg.solve(system.J, s0), rtol=1e-13, atol=1e-13)
    assert_allclose(system.s(res.z), res.s, rtol=0, atol=1e-15)  # s is reported at the final z
    assert res.remnant < 1e-12  # s is affine in z: nothing is left over from the linear model
    assert res.evaluations == 1
    assert [flag for _, flag in system.calls] == [False]  # no Jacobian asked for after the last iteration


@pytest.mark.parametrize("make", LINEAR.values(), ids=LINEAR.keys())
@pytest.mark.parametrize("n", [1, 3, 10])
def test_linear_with_small_eps0_moves_z_by_n_eps0(make, n):
    system = make()
    z0 = np.full(system.maps.index.size, 1.0)
    s0 = system.s(z0)
    delta0 = -np.linalg.solve(system.J, s0)
    peak = float(np.max(np.abs(delta0)))
    eps0 = peak / (4.0 * n)  # every iteration saturates
    res = multirate_update(z0, s0, system.J, system.oracle, n=n, eps0=eps0)
    # each fast iteration moved z by at most eps0 (inf norm) ...
    trail = [z0] + [z for z, _ in system.calls]
    steps = [float(np.max(np.abs(b - a))) for a, b in itertools.pairwise(trail)]
    assert len(steps) == n
    assert max(steps) <= eps0 * (1 + 1e-12)
    # ... so z moved at most n eps0, and exactly that here, along delta0
    assert float(np.max(np.abs(res.z - z0))) <= n * eps0 * (1 + 1e-12)
    assert_allclose(res.z, z0 + delta0 * (n * eps0 / peak), rtol=1e-12, atol=1e-12)
    assert_allclose(res.s, s0 * (1.0 - n * eps0 / peak), rtol=1e-11, atol=1e-12)
    assert res.remnant < 1e-12
    assert res.evaluations == n
    assert [flag for _, flag in system.calls] == [True] * (n - 1) + [False]


@pytest.mark.parametrize("make", LINEAR.values(), ids=LINEAR.keys())
def test_linear_multirate_reaches_s_zero_once_n_eps0_covers_the_newton_step(make):
    system = make()
    z0 = np.full(system.maps.index.size, 1.0)
    s0 = system.s(z0)
    peak = float(np.max(np.abs(np.linalg.solve(system.J, s0))))
    res = multirate_update(z0, s0, system.J, system.oracle, n=5, eps0=peak / 4.5)
    assert_allclose(res.s, 0.0, rtol=0, atol=1e-12)


# -- a nonlinear oracle: s = tan z - c ----------------------------------------------------------------
C_TAN = 0.5


def tan_oracle(z, jacobian):
    s = np.array([math.tan(z[0]) - C_TAN])
    return s, (np.array([[1.0 + math.tan(z[0]) ** 2]]) if jacobian else None)


def test_nonlinear_remnant_equals_hand_value_for_one_iteration():
    z0 = 0.3
    s0 = math.tan(z0) - C_TAN
    J0 = 1.0 + math.tan(z0) ** 2
    res = multirate_update(np.array([z0]), np.array([s0]), np.array([[J0]]), tan_oracle, n=1, eps0=10.0)
    delta = -s0 / J0
    z1 = z0 + delta
    R = (math.tan(z1) - C_TAN) - s0 - J0 * delta
    assert_allclose(res.z, [z1], rtol=1e-15, atol=0)
    assert_allclose(res.s, [math.tan(z1) - C_TAN], rtol=1e-14, atol=0)
    assert res.remnant > 1e-4  # tan is far from linear over this step
    assert_allclose(res.remnant, abs(R / J0), rtol=1e-10, atol=0)


def test_nonlinear_remnant_of_a_saturated_step():
    z0, eps0 = 0.3, 0.05
    s0 = math.tan(z0) - C_TAN
    J0 = 1.0 + math.tan(z0) ** 2
    assert abs(s0 / J0) > eps0  # the step saturates
    res = multirate_update(np.array([z0]), np.array([s0]), np.array([[J0]]), tan_oracle, n=1, eps0=eps0)
    delta = -math.copysign(eps0, s0 / J0)
    R = (math.tan(z0 + delta) - C_TAN) - s0 - J0 * delta
    assert_allclose(res.z, [z0 + delta], rtol=1e-15, atol=0)
    assert res.remnant > 0.0
    assert_allclose(res.remnant, abs(R / J0), rtol=1e-10, atol=0)


def test_nonlinear_iterations_are_newton_steps_with_a_fresh_jacobian():
    z0 = 0.3
    s0 = math.tan(z0) - C_TAN
    J0 = 1.0 + math.tan(z0) ** 2
    res = multirate_update(np.array([z0]), np.array([s0]), np.array([[J0]]), tan_oracle, n=2, eps0=10.0)
    z1 = z0 - s0 / J0
    s1, J1 = math.tan(z1) - C_TAN, 1.0 + math.tan(z1) ** 2
    z2 = z1 - s1 / J1
    s2 = math.tan(z2) - C_TAN
    remnant = max(abs((s1 - s0 - J0 * (z1 - z0)) / J0), abs((s2 - s1 - J1 * (z2 - z1)) / J1))
    assert_allclose(res.z, [z2], rtol=1e-15, atol=0)
    assert_allclose(res.remnant, remnant, rtol=1e-10, atol=0)
    assert abs(s2) < abs(s1) < abs(s0)
    assert abs(s2) < 1e-3 * abs(s0)  # Newton: quadratic convergence


# -- failures -----------------------------------------------------------------------------------------
def _constant_oracle(s_value, J_value=1.0):
    def oracle(z, jacobian):
        return np.array([s_value]), (np.array([[J_value]]) if jacobian else None)
    return oracle


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_s_is_divergence(bad):
    with pytest.raises(DivergenceError, match="non-finite in fast iteration 1"):
        multirate_update(np.array([0.0]), np.array([1.0]), np.array([[1.0]]), _constant_oracle(bad), 3, 1.0)


def test_s_above_its_limit_is_divergence():
    with pytest.raises(DivergenceError, match=r"\|s\| = 2e\+06 passed the bound 1e\+06 in fast iteration 1"):
        multirate_update(np.array([0.0]), np.array([1.0]), np.array([[1.0]]), _constant_oracle(2e6), 3, 1.0,
                         s_limit=1e6)


def test_s_limit_is_checked_in_every_iteration():
    values = iter([10.0, 20.0, 5e6])

    def oracle(z, jacobian):
        return np.array([next(values)]), (np.array([[1.0]]) if jacobian else None)

    with pytest.raises(DivergenceError, match="in fast iteration 3"):
        multirate_update(np.array([0.0]), np.array([1.0]), np.array([[1.0]]), oracle, 3, 1.0, s_limit=1e6)


def test_singular_jacobian_during_the_fast_iterations():
    with pytest.raises(SingularJacobianError):
        multirate_update(np.array([0.0]), np.array([1.0]), np.array([[1.0]]), _constant_oracle(1.0, 0.0),
                         3, 1.0)
    with pytest.raises(SingularJacobianError):
        multirate_update(np.array([0.0]), np.array([1.0]), np.array([[0.0]]), _constant_oracle(1.0), 1, 1.0)


# -- the LTI supplier class in linear systems, through the in-memory coordinator ----------------------
LTI_SOURCE = f"{(ROOT / 'services' / 'lti.py').as_posix()}:LTI"


def test_lti_relative_orders():
    LTI = load_class("services/lti.py:LTI", ROOT)
    first = LTI(A=[[-1.0]], B=[[1.0]], C=[[1.0]])
    second = LTI(A=[[0.0, 1.0], [-1.0, -1.0]], B=[[0.0], [1.0]], C=[[1.0, 0.0]])
    direct = LTI(A=[[-1.0]], B=[[1.0]], C=[[1.0]], D=[[0.5]])
    assert [o.order for o in first.describe().outputs] == [1]
    assert [o.order for o in second.describe().outputs] == [2]
    assert [o.order for o in direct.describe().outputs] == [0]
    # y'' = -x1 - x2 + u of the second one: affine in u with slope 1
    second.step(0.0, 0.1, {"u1": 0.0})
    assert_allclose(second.top({"u1": 2.0})["y1"] - second.top({"u1": 1.0})["y1"], 1.0, rtol=1e-15, atol=0)


def lti_index2(jacobian: str, zquery: str) -> dict:
    """yA' = -yA + z, yB' = -2 yB + 0.5 z (q = 1 each); g = yA + yB: index 2."""
    return {
        "run": {"dt": 0.1, "t_end": 1.0},
        "coordinator": {"lambda": 0.5, "n": 1, "eps0": 1e3, "jacobian": jacobian, "zquery": zquery},
        "subsystem": [
            {"name": "A", "source": LTI_SOURCE, "inputs": {"u1": "z"},
             "parameters": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "x0": [1.0]}},
            {"name": "B", "source": LTI_SOURCE, "inputs": {"u1": "z"},
             "parameters": {"A": [[-2.0]], "B": [[0.5]], "C": [[1.0]], "x0": [0.3]}},
        ],
        "boundary": [{"name": "z", "initial": 2.0}],
        "constraint": [{"name": "g", "outputs": {"A.y1": 1.0, "B.y1": 1.0}}],
    }


LTI_INDEX3_TOML = """
title = "two second-order LTI plants whose outputs cancel: index 3"

[run]
dt = 0.1
t_end = 1.0

[coordinator]
lambda = 0.5
n = 1
eps0 = 1e3
jacobian = "{jacobian}"
zquery = "{zquery}"

[[subsystem]]
name = "A"                  # yA'' = -yA - yA' + z
source = "{source}"
parameters = {{ A = [[0.0, 1.0], [-1.0, -1.0]], B = [[0.0], [1.0]], C = [[1.0, 0.0]], x0 = [1.0, 1.0] }}
inputs = {{ u1 = "z" }}

[[subsystem]]
name = "B"                  # yB'' = -2 yB - 3 yB' + 2 z
source = "{source}"
parameters = {{ A = [[0.0, 1.0], [-2.0, -3.0]], B = [[0.0], [2.0]], C = [[1.0, 0.0]], x0 = [-0.5, 0.2] }}
inputs = {{ u1 = "z" }}

[[boundary]]
name = "z"
initial = 1.0

[[constraint]]
name = "g"
outputs = {{ "A.y1" = 1.0, "B.y1" = 1.0 }}
"""


def _lti_system(index: int, jacobian: str, zquery: str, tmp_path) -> SystemFile:
    if index == 2:
        return SystemFile(parse_system(lti_index2(jacobian, zquery)), None)
    path = tmp_path / "index3.toml"
    path.write_text(LTI_INDEX3_TOML.format(source=LTI_SOURCE, jacobian=jacobian, zquery=zquery),
                    encoding="utf-8")
    return load_system(path)


@pytest.mark.parametrize("zquery", ["exact", "window"])
@pytest.mark.parametrize(
    ("jacobian", "tol"),
    # central differences of an affine top are exact up to round-off / h ~ 1e-16 / 1e-6
    [("auto", 1e-10), ("fd", 1e-8)],
)
@pytest.mark.parametrize("index", [2, 3])
def test_lti_systems_reach_s_zero_in_one_fast_iteration(index, jacobian, tol, zquery, tmp_path):
    system = _lti_system(index, jacobian, zquery, tmp_path)
    out = tmp_path / "run"
    summary = run_memory(system, out)
    assert summary.status == "completed", summary.message
    assert summary.index == {"g": index}
    assert summary.config["coordinator"]["zquery"] == zquery
    header, rows = read_results(out / "results.csv")
    assert len(rows) == 11
    s = np.array([r[header.index("s.g")] for r in rows])
    remnant = np.array([r[header.index("remnant")] for r in rows])
    assert abs(s[0]) > 0.5  # z0 is inconsistent at t = 0
    assert abs(s[1]) < tol  # one fast iteration with eps0 = 1e3 lands on s = 0 at the first step ...
    assert np.max(np.abs(s[1:])) < tol  # ... and at every step after it
    assert np.max(remnant[1:]) < tol  # linear: no remnant


# -- the scalar form of the fast loop: the array form's iterations, on floats -------------------------
def _scalar(oracle):
    def scalar(z, jacobian):
        s, J = oracle(np.array([z]), jacobian)
        return float(s[0]), (float(J[0, 0]) if J is not None else None)
    return scalar


@settings(max_examples=200, deadline=None)
@given(z0=st.floats(-1.2, 1.2), c=st.floats(-3.0, 3.0), n=st.integers(1, 12),
       eps0=st.floats(1e-4, 10.0))
def test_scalar_form_is_bit_identical_to_the_array_form(z0, c, n, eps0):
    def oracle(z, jacobian):
        s = np.array([math.tan(z[0]) - c])
        return s, (np.array([[1.0 + math.tan(z[0]) ** 2]]) if jacobian else None)

    s0, J0 = oracle(np.array([z0]), True)
    try:
        want = multirate_update(np.array([z0]), s0, J0, oracle, n, eps0, s_limit=1e8)
    except (DivergenceError, SingularJacobianError) as exc:
        with pytest.raises(type(exc), match=re.escape(str(exc))):
            multirate_update_scalar(z0, float(s0[0]), float(J0[0, 0]), _scalar(oracle), n, eps0, s_limit=1e8)
        return
    got = multirate_update_scalar(z0, float(s0[0]), float(J0[0, 0]), _scalar(oracle), n, eps0, s_limit=1e8)
    assert got.z.tolist() == want.z.tolist() and got.s.tolist() == want.s.tolist()
    assert (got.remnant, got.evaluations, got.saturated, got.jacobian) == \
        (want.remnant, want.evaluations, want.saturated, want.jacobian)


@pytest.mark.parametrize("oracle, J0, error", [
    (_constant_oracle(math.nan), 1.0, "non-finite in fast iteration 1"),
    (_constant_oracle(2e6), 1.0, r"\|s\| = 2e\+06 passed the bound 1e\+06"),
    (_constant_oracle(1.0, 0.0), 1.0, "zero"),
    (_constant_oracle(1.0), math.inf, "not finite"),
])
def test_scalar_form_fails_as_the_array_form(oracle, J0, error):
    for run in (lambda: multirate_update(np.array([0.0]), np.array([1.0]), np.array([[J0]]), oracle, 3, 1.0,
                                         s_limit=1e6),
                lambda: multirate_update_scalar(0.0, 1.0, J0, _scalar(oracle), 3, 1.0, s_limit=1e6)):
        with pytest.raises((DivergenceError, SingularJacobianError), match=error):
            run()

"""The window form's Chebyshev kernel: exactness on polynomials, accuracy and gradients on analytic
functions, honest non-convergence with a pole in the window, nested sample reuse, tensor windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from cosim_bus.numerics import chebyshev as ch


def test_nodes_are_nested_and_include_the_ends():
    assert ch.nodes(8)[0] == 1.0 and ch.nodes(8)[-1] == -1.0
    assert_allclose(ch.nodes(16)[::2], ch.nodes(8), atol=1e-15)


def test_coefficients_of_chebyshev_polynomials_are_unit_vectors():
    d = 8
    x = ch.nodes(d)
    for k in range(d + 1):
        c = ch.coefficients(np.cos(k * np.arccos(x))[None, :])[0]
        expected = np.zeros(d + 1)
        expected[k] = 1.0
        assert_allclose(c, expected, atol=1e-14)


@pytest.mark.parametrize("theta", [-1.0, -0.37, 0.0, 0.5, 1.0])
def test_a_cubic_is_reproduced_with_its_gradient(theta):
    def f(th):
        return np.stack([2 + 3 * th[:, 0] - th[:, 0] ** 3, np.full(len(th), 5.0)], axis=1)

    fit = ch.fit_adaptive(f, p=1, n_out=2, tol=1e-12, max_samples=129)
    # degree 4 still has c_3 in its top half, so the fit doubles once: 9 samples, then exact
    assert fit.converged and fit.degree == 8 and fit.samples == 9
    value, grad = ch.evaluate(fit.coeffs, np.array([theta]))
    assert_allclose(value, [2 + 3 * theta - theta**3, 5.0], atol=1e-13)
    assert_allclose(grad[:, 0], [3 - 3 * theta**2, 0.0], atol=1e-12)


def test_tan_away_from_its_poles_to_round_off_reusing_samples():
    center, half = -0.09, 1.0  # tan over [-1.09, 0.91]: poles at +-pi/2 outside

    calls = []

    def f(th):
        calls.append(len(th))
        return np.tan(center + half * th)

    fit = ch.fit_adaptive(f, p=1, n_out=1, tol=1e-10, max_samples=129)
    assert fit.converged
    assert sum(calls) == fit.samples == fit.degree + 1  # every doubling sampled only the new nodes
    for theta in np.linspace(-1, 1, 41):
        value, grad = ch.evaluate(fit.coeffs, np.array([theta]))
        z = center + half * theta
        assert abs(value[0] - math.tan(z)) < 1e-12
        assert abs(grad[0, 0] / half - (1 + math.tan(z) ** 2)) < 1e-9


def test_a_pole_inside_the_window_is_reported_not_converged():
    fit = ch.fit_adaptive(lambda th: np.tan(2.0 * th), p=1, n_out=1, tol=1e-10, max_samples=129)  # pole at 0.785
    assert not fit.converged and fit.error[0] > 1e-3 and fit.samples <= 129


def test_tensor_window_in_two_dimensions():
    def f(th):
        return (np.sin(th[:, 0]) * np.exp(0.5 * th[:, 1]))[:, None]

    fit = ch.fit_adaptive(f, p=2, n_out=1, tol=1e-12, max_samples=4096)
    assert fit.converged and fit.coeffs.shape == (1, fit.degree + 1, fit.degree + 1)
    value, grad = ch.evaluate(fit.coeffs, np.array([0.3, -0.7]))
    assert abs(value[0] - math.sin(0.3) * math.exp(-0.35)) < 1e-13
    assert_allclose(grad[0], [math.cos(0.3) * math.exp(-0.35), 0.5 * math.sin(0.3) * math.exp(-0.35)], atol=1e-11)


def test_tail_error_tracks_the_truncation():
    c = np.array([[1.0, 0.5, 0.25, 1e-3, 1e-6]])
    assert ch.tail_error(c)[0] == pytest.approx(2e-3)  # degree 4: the last two, 3 and 4
    c = np.array([[1.0] + [0.1] * 9 + [1e-9, 0.0, 1e-12]])  # degree 12: the last three, 10 to 12
    assert ch.tail_error(c)[0] == pytest.approx(2e-9)
    odd = np.zeros((1, 9))
    odd[0, 7] = 1e-3  # an odd function whose even top coefficient is 0 still shows its tail
    assert ch.tail_error(odd)[0] == pytest.approx(2e-3)


@pytest.mark.parametrize("degree", [0, 1, 2, 5, 16, 64])
@pytest.mark.parametrize("theta", [-1.0, -0.73, 0.0, 0.31, 1.0])
def test_scalar_evaluation_matches_the_array_form(degree, theta):
    rng = np.random.default_rng(degree)
    c = rng.normal(size=degree + 1) / (1.0 + np.arange(degree + 1)) ** 2
    value, grad = ch.evaluate(c[None, :], np.array([theta]))
    got = ch.evaluate_scalar(c.tolist(), theta)
    assert_allclose(got, [value[0], grad[0, 0]], rtol=1e-12, atol=1e-13)


def test_the_next_fit_starts_at_the_degree_that_sufficed_or_half_of_it():
    tol = 1e-9
    smooth = ch.fit_adaptive(lambda th: np.exp(0.3 * th), p=1, n_out=1, tol=tol, max_samples=129)
    start = ch.next_start_degree(smooth.coeffs, tol)
    assert start in (smooth.degree, smooth.degree // 2)
    again = ch.fit_adaptive(lambda th: np.exp(0.3 * th), p=1, n_out=1, tol=tol, max_samples=129,
                            start_degree=start)
    assert again.converged and again.samples <= smooth.samples
    assert_allclose(again.coeffs[0, :3], smooth.coeffs[0, :3], rtol=0, atol=tol)
    # a polynomial of degree 3 fitted at degree 16: its upper coefficients are round-off, so come down
    c = np.zeros((1, 17))
    c[0, :4] = [1.0, 0.5, 0.25, 0.125]
    assert ch.next_start_degree(c, tol) == 8
    c[0, 12] = 1e-3  # a real tail: stay at 16
    assert ch.next_start_degree(c, tol) == 16
    # two dimensions: the highest degree along any axis counts
    c2 = np.zeros((1, 9, 9))
    c2[0, 0, 0], c2[0, 1, 2] = 1.0, 0.1
    assert ch.next_start_degree(c2, tol) == 4
    c2[0, 0, 7] = 1e-2
    assert ch.next_start_degree(c2, tol) == 8


def test_high_degrees_go_through_the_fft_and_agree_with_the_matrix():
    from cosim_bus.numerics import chebyshev

    rng = np.random.default_rng(7)
    for d in (1, 5, 64, chebyshev.MATRIX_DEGREE):
        values = rng.normal(size=(2, d + 1))
        np.testing.assert_allclose(chebyshev._dct_fft(values, 1), values @ chebyshev._dct_matrix(d).T,
                                   rtol=0, atol=1e-12 * (1 + d))
    # above the matrix degree no matrix is built (a request cannot make the service hold d^2 floats)
    d = 4 * chebyshev.MATRIX_DEGREE
    with pytest.raises(ValueError, match="FFT"):
        chebyshev._dct_matrix(d)
    x = chebyshev.nodes(d)
    c = chebyshev.coefficients(np.cos(3 * np.arccos(x))[None, :])  # T_3 sampled at degree 1024
    want = np.zeros(d + 1)
    want[3] = 1.0
    np.testing.assert_allclose(c[0], want, atol=1e-12)

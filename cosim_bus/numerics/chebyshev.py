"""Chebyshev representations of y^(q) over a window of trial inputs (the window form of the z-query).

A subsystem samples y^(q) on a tensor grid of Chebyshev points of the second kind over the window
theta in [-1, 1]^p (theta maps affinely to the inputs), doubling the degree until the coefficient tail
says the interpolant is accurate to ``tol``; the nodes are nested, so each doubling reuses every earlier
sample. The coordinator evaluates the series and its gradient at trial points locally.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["nodes", "coefficients", "evaluate", "evaluate_scalar", "tail_error", "ChebFit", "fit_adaptive",
           "next_start_degree", "START_DEGREE"]

FloatArray = NDArray[np.float64]


@lru_cache(maxsize=32)
def nodes(d: int) -> FloatArray:
    """Chebyshev points of the second kind, x_j = cos(pi j / d), j = 0..d (x_0 = 1, x_d = -1)."""
    x = np.zeros(1) if d == 0 else np.cos(np.pi * np.arange(d + 1) / d)
    x.setflags(write=False)
    return x


#: Up to this degree the DCT is a cached matrix product (at most 32 matrices of 257^2 floats, 17 MB);
#: above it an FFT, whatever degree a request asks for, so that no request can fill the memory.
MATRIX_DEGREE = 256


@lru_cache(maxsize=32)
def _dct_matrix(d: int) -> FloatArray:
    """M with c = M @ f: Chebyshev coefficients of degree d from samples at :func:`nodes` (DCT-I)."""
    if d > MATRIX_DEGREE:
        raise ValueError(f"degree {d} is above {MATRIX_DEGREE}: use the FFT (_dct_fft)")
    if d == 0:
        return np.ones((1, 1))
    j = np.arange(d + 1)
    m = (2.0 / d) * np.cos(np.pi * np.outer(j, j) / d)
    m[:, 0] /= 2.0
    m[:, d] /= 2.0
    m[0, :] /= 2.0
    m[d, :] /= 2.0
    m.setflags(write=False)
    return m


def _dct_fft(c: FloatArray, axis: int) -> FloatArray:
    """The DCT-I of :func:`_dct_matrix` along ``axis`` by a real FFT of the even extension (O(d log d))."""
    d: int = c.shape[axis] - 1
    if d == 0:
        return c.copy()
    inner = np.flip(np.take(c, np.arange(1, d), axis=axis), axis=axis)
    spectrum = np.fft.rfft(np.concatenate([c, inner], axis=axis), axis=axis).real / d
    first = [slice(None)] * c.ndim
    first[axis] = slice(0, d + 1, d)  # the two end degrees are halved
    spectrum[tuple(first)] /= 2.0
    return spectrum


def coefficients(values: FloatArray) -> FloatArray:
    """Tensor Chebyshev coefficients from samples on the grid of :func:`nodes`.

    Parameters
    ----------
    values : (n_out, d_1 + 1, ..., d_p + 1) array
        Samples, axis i + 1 running over the nodes of dimension i.
    """
    c = np.asarray(values, dtype=float)
    for axis in range(1, c.ndim):
        if c.shape[axis] - 1 > MATRIX_DEGREE:
            c = _dct_fft(c, axis)
            continue
        m = _dct_matrix(c.shape[axis] - 1)
        c = np.moveaxis(np.tensordot(c, m, axes=([axis], [1])), -1, axis) if c.ndim > 2 else c @ m.T
    return c


@lru_cache(maxsize=32)
def _degrees(d: int) -> FloatArray:
    k = np.arange(d + 1, dtype=float)
    k.setflags(write=False)
    return k


def _basis(d: int, theta: float) -> tuple[FloatArray, FloatArray]:
    """T_k(theta) and T_k'(theta) for k = 0..d, with theta in [-1, 1]."""
    k = _degrees(d)
    th = min(1.0, max(-1.0, float(theta)))
    if abs(th) > 1.0 - 1e-12:
        sign = 1.0 if th > 0 else -1.0
        return sign**k, sign ** (k + 1) * k * k
    phi = np.arccos(th)
    return np.cos(k * phi), k * np.sin(k * phi) / np.sin(phi)


def evaluate(coeffs: FloatArray, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Values (n_out,) and gradient (n_out, p) of the series at one point theta (p,) in [-1, 1]^p."""
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    p = coeffs.ndim - 1
    if p == 1:  # the common case, without the tensor bookkeeping
        T, dT = _basis(coeffs.shape[1] - 1, theta[0])
        return coeffs @ T, (coeffs @ dT)[:, None]
    bases = [_basis(coeffs.shape[i + 1] - 1, theta[i]) for i in range(p)]
    value = coeffs
    for i in range(p):  # contract the last remaining grid axis each time
        value = value @ bases[p - 1 - i][0]
    grad = np.empty((coeffs.shape[0], p))
    for j in range(p):
        g = coeffs
        for i in range(p):
            axis_dim = p - 1 - i
            g = g @ (bases[axis_dim][1] if axis_dim == j else bases[axis_dim][0])
        grad[:, j] = g
    return value, grad


def evaluate_scalar(coeffs: Sequence[float], theta: float) -> tuple[float, float]:
    """Value and derivative of one series sum_k c_k T_k(theta), on Python floats (Clenshaw's recurrence).

    The per-iteration form of :func:`evaluate` for one input and one output: the derivative is the
    series sum_k k c_k U_(k-1)(theta), summed by the same recurrence.
    """
    x2 = 2.0 * theta
    b1 = b2 = 0.0  # value: b_k = c_k + 2 theta b_(k+1) - b_(k+2)
    e1 = e2 = 0.0  # derivative: e_k = (k + 1) c_(k+1) + 2 theta e_(k+1) - e_(k+2)
    for k in range(len(coeffs) - 1, 0, -1):
        c = coeffs[k]
        b1, b2 = c + x2 * b1 - b2, b1
        e1, e2 = k * c + x2 * e1 - e2, e1
    return coeffs[0] + theta * b1 - b2, e1


def _tail_start(d: int) -> int:
    """First degree of the tail: the last quarter of the degrees, and at least two (both parities)."""
    return d + 1 - max(2, (d + 3) // 4)


def tail_error(coeffs: FloatArray) -> FloatArray:
    """Error estimate per output: twice the largest coefficient in the last quarter of degrees (at least
    the last two) of any axis.

    For an analytic function the coefficients decay geometrically, so the truncation error is of the
    order of the last coefficients; a function that is exactly a low-degree polynomial gives ~0. Two
    coefficients at least, so that an even or odd function cannot hide its tail in the other parity.
    """
    n_out, p = coeffs.shape[0], coeffs.ndim - 1
    est = np.zeros(n_out)
    for axis in range(1, p + 1):
        d = coeffs.shape[axis] - 1
        if d < 2:
            continue
        tail = np.take(coeffs, np.arange(_tail_start(d), d + 1), axis=axis)
        est = np.maximum(est, 2.0 * np.max(np.abs(tail.reshape(n_out, -1)), axis=1))
    return est


@dataclass(frozen=True)
class ChebFit:
    """An adaptive fit: coefficients (n_out, d+1, ..., d+1), the estimate per output, and its cost."""

    coeffs: FloatArray
    degree: int
    error: FloatArray
    converged: bool
    samples: int


#: The degree a fit starts at when nothing better is known.
START_DEGREE = 4


def fit_adaptive(f: Callable[[FloatArray], FloatArray], p: int, n_out: int, tol: float,
                 max_samples: int, start_degree: int = START_DEGREE) -> ChebFit:
    """Fit f over [-1, 1]^p, doubling the degree from ``start_degree`` until converged.

    Parameters
    ----------
    f : callable
        ``f(theta)`` with theta (m, p) returns values (m, n_out).
    tol : float
        Accepted error per output: ``error <= tol * max(1, max |values|)``.
    max_samples : int
        No grid larger than this is sampled; the last fit is returned with ``converged=False``.
    """
    d = max(1, start_degree)
    if (d + 1) ** p > max_samples:
        d = max(1, int(max_samples ** (1.0 / p)) - 1)
    if p == 1:
        return _fit_1d(f, n_out, tol, max_samples, d)
    grid: FloatArray | None = None
    samples = 0
    fit: ChebFit | None = None
    while True:
        x = nodes(d)
        shape = (d + 1,) * p
        new = np.empty((n_out, *shape))
        mask = np.ones(shape, dtype=bool)
        if grid is not None:  # the previous grid is every other node of this one
            old = tuple(slice(0, d + 1, 2) for _ in range(p))
            new[(slice(None), *old)] = grid
            mask[old] = False
        idx = np.argwhere(mask)
        if len(idx):
            pts = x[idx]
            vals = np.asarray(f(pts), dtype=float).reshape(len(idx), n_out)
            samples += len(idx)
            new[(slice(None), *idx.T)] = vals.T
        grid = new
        c = coefficients(grid)
        err = tail_error(c)
        scale = np.maximum(1.0, np.max(np.abs(grid.reshape(n_out, -1)), axis=1))
        ok = bool(np.all(np.isfinite(c)) and np.all(err <= tol * scale))
        fit = ChebFit(coeffs=c, degree=d, error=err, converged=ok, samples=samples)
        if ok or (2 * d + 1) ** p > max_samples or not np.all(np.isfinite(c)):
            return fit
        d *= 2


def _fit_1d(f: Callable[[FloatArray], FloatArray], n_out: int, tol: float, max_samples: int,
            d: int) -> ChebFit:
    """:func:`fit_adaptive` for p = 1: the same nested doubling with one matrix product per degree."""
    vals = np.asarray(f(nodes(d)[:, None]), dtype=float).reshape(d + 1, n_out)
    samples = d + 1
    while True:
        c = vals.T @ _dct_matrix(d).T  # (n_out, d + 1)
        # (array methods, not np.max & co.: this runs on every step of every windowed subsystem)
        err = 2.0 * np.abs(c[:, _tail_start(d):]).max(axis=1) if d >= 2 else np.zeros(n_out)
        scale = np.abs(vals).max(axis=0)
        finite = bool(np.isfinite(c).all())
        ok = finite and bool((err <= tol * np.maximum(scale, 1.0)).all())
        if ok or not finite or 2 * d + 1 > max_samples:
            return ChebFit(coeffs=c, degree=d, error=err, converged=ok, samples=samples)
        fresh = np.asarray(f(nodes(2 * d)[1::2, None]), dtype=float).reshape(d, n_out)
        merged = np.empty((2 * d + 1, n_out))
        merged[0::2] = vals
        merged[1::2] = fresh
        vals, d, samples = merged, 2 * d, samples + d


def next_start_degree(coeffs: FloatArray, tol: float) -> int:
    """Where the next fit of a slowly changing y^(q) should start doubling: the degree this fit needed,
    or half of it when every coefficient above the half is below ``tol`` (relative to max(1, |c_0|)); never
    below the usual start of 4.

    Starting at the degree that sufficed last time fits a smooth function in one round of samples
    instead of log2(d / 4) + 1 rounds; halving lets the degree come down again when y^(q) gets simpler.
    """
    d: int = coeffs.shape[1] - 1
    if d <= START_DEGREE:
        return START_DEGREE
    grid = np.indices(coeffs.shape[1:]).max(axis=0) if coeffs.ndim > 2 else np.arange(d + 1)
    upper = np.abs(coeffs[:, grid > d // 2])
    scale = max(1.0, float(np.abs(coeffs.reshape(coeffs.shape[0], -1)[:, 0]).max()))
    return max(START_DEGREE, d // 2) if float(upper.max()) <= tol * scale else d

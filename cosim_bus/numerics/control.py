"""The discrete-time sliding-mode control law (docs/algorithm.md §4, the paper's Eqs. 42 and 44-45).

Kernel functions on numpy arrays, and :func:`multirate_update`, the fast loop of Table 1 from point B:
n Newton steps on s(z) = 0, each saturated to eps0. It evaluates s and J through an *oracle*, so it
never knows whether the values come from local functions, a memory transport or the bus.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from ..errors import DivergenceError, SingularJacobianError

__all__ = [
    "saturate",
    "newton_direction",
    "fd_steps",
    "UpdateResult",
    "Oracle",
    "multirate_update",
    "ScalarOracle",
    "multirate_update_scalar",
    "StepRecord",
    "growing",
    "Causes",
    "causes",
    "InitialSolve",
    "solve_initial",
    "DRIFT_S",
    "drifting",
]

FloatArray = NDArray[np.float64]

#: An oracle returns (s, J) at a trial z; J may be None when not asked for (``jacobian=False``).
Oracle = Callable[[FloatArray, bool], tuple[FloatArray, FloatArray | None]]

# Reciprocal condition number below which J counts as singular: a Newton direction would be noise.
_RCOND_MIN = 1e-13
# A step this small relative to |z| leaves z as it is (a few ulps): iterating further changes nothing.
_NOOP = 4 * np.finfo(float).eps
_TINY = float(np.finfo(float).tiny)


def saturate(delta0: FloatArray, eps0: float) -> FloatArray:
    """Limit a step to eps0 in the infinity norm, keeping its direction.

    For p = 1 this is the scalar clip to [-eps0, eps0]; for p > 1 the whole vector is scaled by
    ``min(1, eps0 / ||delta0||_inf)``, so the Newton direction is kept (a componentwise clip would turn it).
    """
    delta0 = np.asarray(delta0, dtype=float)
    peak = float(np.abs(delta0).max()) if delta0.size else 0.0
    if peak <= eps0:
        return delta0.copy()
    return delta0 * (eps0 / peak)


def newton_direction(J: FloatArray, s: FloatArray) -> FloatArray:
    """delta0 = -J^-1 s.

    Raises
    ------
    SingularJacobianError
        If J is not finite or its reciprocal condition number is below 1e-13.
    """
    J = np.atleast_2d(J)
    if J.shape == (1, 1):
        j = float(J[0, 0])
        if not math.isfinite(j):
            raise SingularJacobianError(f"the Jacobian ds/dz is not finite: {j}")
        if abs(j) < _TINY:
            raise SingularJacobianError(f"the Jacobian ds/dz is zero ({j:g})")
        direction: FloatArray = -np.asarray(s, dtype=float) / j
        return direction
    if not np.isfinite(J).all():
        raise SingularJacobianError(f"the Jacobian ds/dz is not finite: {J.tolist()}")
    cond = np.linalg.cond(J)
    if not np.isfinite(cond) or 1.0 / cond < _RCOND_MIN:
        raise SingularJacobianError(f"the Jacobian ds/dz is singular (condition number {cond:.3g})")
    return -np.linalg.solve(J, np.asarray(s, dtype=float))


def fd_steps(z: FloatArray, rel: float) -> FloatArray:
    """Central-difference steps h_l = rel * max(1, |z_l|) (docs/algorithm.md §3)."""
    return rel * np.maximum(1.0, np.abs(z))


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one macro step of the control law."""

    z: FloatArray  # (p,) z_{k+1}
    s: FloatArray  # (p,) s(x_{k+1}, z_{k+1})
    remnant: float  # max over the fast iterations of ||J^-1 R||_inf
    evaluations: int  # oracle calls made (the first, given, not counted)
    saturated: int = 0  # fast iterations whose Newton step was cut to eps0
    jacobian: float = math.nan  # smallest |singular value| of J met, a measure of how well s responds to z
    ended_saturated: bool = False  # the last fast iteration's step was cut: z is still reaching s = 0


def multirate_update(
    z: FloatArray,
    s: FloatArray,
    J: FloatArray,
    oracle: Oracle,
    n: int,
    eps0: float,
    s_limit: float = np.inf,
) -> UpdateResult:
    """Run the n fast iterations of Table 1 from z_k, given s and J already evaluated at z_k.

    Each iteration: delta0 = -J^-1 s, delta = sat(delta0), z = z + delta; then s and J are evaluated at the
    new z (J only if another iteration follows). The remnant R = s(z+delta) - s(z) - J delta of every
    iteration comes for free from the next evaluation. When delta falls below round-off of z (s is zero
    to machine precision) the loop stops: the remaining iterations would leave z unchanged.

    Parameters
    ----------
    z, s : (p,) arrays
        z_k and s(x_{k+1}, z_k).
    J : (p, p) array
        ds/dz at z_k.
    oracle : callable
        ``oracle(z, jacobian) -> (s, J or None)`` at the current state x_{k+1}.
    n : int
        Fast iterations, n >= 1 (n = 1: the single-rate law).
    eps0 : float
        Saturation threshold, in units of z.
    s_limit : float
        |s| above this is divergence.

    Raises
    ------
    SingularJacobianError, DivergenceError
    """
    z = np.asarray(z, dtype=float)
    s = np.asarray(s, dtype=float)
    remnant = 0.0
    evaluations = saturated = 0
    j_min = _smallest_singular(J)
    cut = False
    for i in range(n):
        delta0 = newton_direction(J, s)
        delta = saturate(delta0, eps0)
        cut = float(np.abs(delta0).max()) > eps0
        if cut:
            saturated += 1
        if float(np.abs(delta).max()) <= _NOOP * max(1.0, float(np.abs(z).max())):
            cut = False
            break  # z would not change beyond round-off: the remaining iterations are no-ops
        z_next = z + delta
        s_next, J_next = oracle(z_next, i < n - 1)
        evaluations += 1
        peak = float(np.abs(s_next).max())
        if not (math.isfinite(peak) and np.isfinite(z_next).all()):
            raise DivergenceError(f"s or z became non-finite in fast iteration {i + 1} (z = {z_next.tolist()})")
        if peak > s_limit:
            raise DivergenceError(f"|s| = {peak:.3g} passed the bound {s_limit:g} in fast iteration {i + 1}")
        R = s_next - s - np.atleast_2d(J) @ delta
        remnant = max(remnant, float(np.abs(newton_direction(J, -R)).max()))
        z, s = z_next, s_next
        if J_next is not None:
            J = J_next
            j_min = min(j_min, _smallest_singular(J))
    return UpdateResult(z=z, s=s, remnant=remnant, evaluations=evaluations, saturated=saturated, jacobian=j_min,
                        ended_saturated=cut)


#: The scalar form of :data:`Oracle` (p = 1): ``oracle(z, jacobian) -> (s, J or None)`` on floats.
ScalarOracle = Callable[[float, bool], tuple[float, float | None]]


def _scalar_direction(j: float, s: float) -> float:
    """-s / j, with the checks of :func:`newton_direction` for a 1 x 1 Jacobian."""
    if not math.isfinite(j):
        raise SingularJacobianError(f"the Jacobian ds/dz is not finite: {j}")
    if abs(j) < _TINY:
        raise SingularJacobianError(f"the Jacobian ds/dz is zero ({j:g})")
    return -s / j


def multirate_update_scalar(
    z: float,
    s: float,
    J: float,
    oracle: ScalarOracle,
    n: int,
    eps0: float,
    s_limit: float = math.inf,
) -> UpdateResult:
    """:func:`multirate_update` for one boundary variable, on Python floats.

    The same iterations, the same floating-point operations in the same order and the same errors as the
    array form with p = 1, without the cost of numpy calls on arrays of one element (the fast loop of
    a scalar junction runs n times per macro step).
    """
    remnant = 0.0
    evaluations = saturated = 0
    j_min = abs(J)
    cut = False
    for i in range(n):
        delta0 = _scalar_direction(J, s)
        size = abs(delta0)
        delta = delta0 if size <= eps0 else delta0 * (eps0 / size)
        cut = size > eps0
        if cut:
            saturated += 1
        if abs(delta) <= _NOOP * max(1.0, abs(z)):
            cut = False
            break  # z would not change beyond round-off: the remaining iterations are no-ops
        z_next = z + delta
        s_next, J_next = oracle(z_next, i < n - 1)
        evaluations += 1
        peak = abs(s_next)
        if not (math.isfinite(peak) and math.isfinite(z_next)):
            raise DivergenceError(f"s or z became non-finite in fast iteration {i + 1} (z = {[z_next]})")
        if peak > s_limit:
            raise DivergenceError(f"|s| = {peak:.3g} passed the bound {s_limit:g} in fast iteration {i + 1}")
        R = s_next - s - J * delta
        remnant = max(remnant, abs(_scalar_direction(J, -R)))
        z, s = z_next, s_next
        if J_next is not None:
            J = J_next
            j_min = min(j_min, abs(J))
    return UpdateResult(z=np.array([z]), s=np.array([s]), remnant=remnant, evaluations=evaluations,
                        saturated=saturated, jacobian=j_min, ended_saturated=cut)


def _smallest_singular(J: FloatArray) -> float:
    J = np.atleast_2d(J)
    return abs(float(J[0, 0])) if J.shape == (1, 1) else float(np.linalg.svd(J, compute_uv=False)[-1])


@dataclass(frozen=True)
class InitialSolve:
    """What :func:`solve_initial` came to: z_0 and s there, the Newton steps taken, whether they settled."""

    z: FloatArray
    s: FloatArray
    iterations: int
    converged: bool


def solve_initial(z: FloatArray, free: NDArray[np.bool_], oracle: Oracle, max_iter: int = 50,
                  rtol: float = 1e-12) -> InitialSolve:
    """z_0 with s(x_0, z_0) = 0 in the components ``free`` (the others held): Newton's method on the oracle,
    least squares where fewer components are free than there are constraints.

    Where the initial state is consistent (g = g' = ... = g^(r-2) = 0 at t_0), s = lambda^(r-1) g^(r-1), so
    s = 0 is the consistent value of z: the one that makes the constraints' highest derivative vanish.
    It settles when a step moves every free component by less than ``rtol * max(1, |z|)``.

    Raises
    ------
    SingularJacobianError
        When s does not depend on the free components at the first guess (J's free columns are zero); where
        that happens at a later iterate, Newton's method ran away, and the result says it did not settle.
    """
    z = np.array(z, dtype=float)
    cols = np.flatnonzero(free)
    s, J = oracle(z, True)
    for it in range(1, max_iter + 1):
        assert J is not None
        Jf = np.atleast_2d(J)[:, cols]
        if not np.all(np.isfinite(Jf)) or not np.any(Jf):
            if it > 1:  # Newton's method ran away to where s no longer responds
                return InitialSolve(z, s, it - 1, False)
            raise SingularJacobianError("ds/dz at the initial point does not depend on the boundary variables "
                                        "to be made consistent")
        step: FloatArray = newton_direction(Jf, s) if Jf.shape[0] == Jf.shape[1] else \
            -np.linalg.lstsq(Jf, s, rcond=None)[0].astype(float)
        z[cols] += step
        if not np.all(np.isfinite(z)):
            return InitialSolve(z, s, it, False)
        s, J = oracle(z, True)
        if not np.all(np.isfinite(s)):
            return InitialSolve(z, s, it, False)
        if np.all(np.abs(step) <= rtol * np.maximum(1.0, np.abs(z[cols]))):
            return InitialSolve(z, s, it, True)
    return InitialSolve(z, s, max_iter, False)


@dataclass(frozen=True)
class StepRecord:
    """What the divergence monitor keeps of one macro step."""

    s: float  # max |s| after the step
    saturated: float  # fraction of the n fast iterations cut to eps0
    remnant: float  # max ||J^-1 R|| of the step
    jacobian: float  # smallest |J| met in the step


def growing(history: list[StepRecord], window: int, growth: float, floor: float) -> bool:
    """|s| rose at every one of the last ``window`` steps, by ``growth`` overall, and is above ``floor``."""
    if len(history) <= window:
        return False
    recent = [h.s for h in history[-window - 1:]]
    rising = all(b > a for a, b in pairwise(recent))
    return rising and recent[-1] > floor and recent[-1] >= growth * max(recent[0], np.finfo(float).tiny)


@dataclass(frozen=True)
class Causes:
    """What the last steps of a run show of the paper's convergence condition (Eq. 50), as numbers."""

    saturated: float  # mean fraction of the fast iterations cut to eps0
    remnant: float  # largest remnant |J^-1 R|
    jacobian: float  # smallest |ds/dz|


def causes(history: Sequence[StepRecord], last: int = 20) -> Causes | None:
    """The :class:`Causes` of the last ``last`` steps (None before any step)."""
    if not history:
        return None
    recent = list(history)[-last:]
    return Causes(saturated=float(np.mean([h.saturated for h in recent])),
                  remnant=max(h.remnant for h in recent), jacobian=min(h.jacobian for h in recent))


#: A late max|s| at or below this fraction of ``tol`` is s = 0 to round-off: s has converged.
DRIFT_S = 1e-9


def drifting(late_s: float, late_g: float, tol: float) -> bool:
    """Whether s has converged (late max|s| <= DRIFT_S * tol) while |g| has not (late max|g| >= tol).

    Eq. 50 is met then: s = 0 holds at every step's end. What stays is the drift of g within the steps,
    on rows of index 2 or more (on an index-1 row s is g).
    """
    return (math.isfinite(late_s) and math.isfinite(late_g) and late_s <= DRIFT_S * tol and late_g >= tol)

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
    "diagnose",
    "DRIFT_S",
    "drifting",
    "DriftRow",
    "drift_advice",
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


def diagnose(history: list[StepRecord], n: int, eps0: float, lam: float) -> str:
    """Which parameter to change, by the paper's convergence condition (Eq. 50), from recent steps.

    Eq. 50 asks, roughly, that n eps0 exceed the drift of s per step (seen as Newton steps cut to eps0)
    and that the remnant |J^-1 R| stay below eps0 (else the update overshoots where s is nonlinear in z).
    A small |J| (it scales as lambda^(r-1)) makes both worse.
    """
    if not history:
        return ""
    recent = history[-20:]
    sat = float(np.mean([h.saturated for h in recent]))
    rem = max(h.remnant for h in recent)
    jac = min(h.jacobian for h in recent)
    advice = []
    if rem > eps0:
        advice.append(f"the remnant |J^-1 R| reached {rem:.3g} > eps0 = {eps0:g}: s is too nonlinear in z over one "
                      "update, so lower eps0 (and raise n to keep n * eps0)")
    if sat >= 0.5:
        advice.append(f"{100 * sat:.0f} % of the fast iterations were cut to eps0: z cannot follow the drift of s "
                      f"with n * eps0 = {n * eps0:g} per step, so raise n (or eps0, if the remnant allows)")
    if jac < 1e-3:
        advice.append(f"|ds/dz| fell to {jac:.3g}: with lambda = {lam:g} s barely responds to z, so raise lambda "
                      "(J scales as lambda^(r-1)) or raise n")
    if not advice:
        advice.append(f"no single cause stands out (cut iterations {100 * sat:.0f} %, remnant {rem:.3g}, "
                      f"|J| {jac:.3g}); check the subsystems' step size and stability")
    return "; ".join(advice)



#: A late max|s| at or below this fraction of ``tol`` is s = 0 to round-off: s has converged.
DRIFT_S = 1e-9


def drifting(late_s: float, late_g: float, tol: float) -> bool:
    """Whether s has converged (late max|s| <= DRIFT_S * tol) while |g| has not (late max|g| >= tol).

    Eq. 50 is met then: s = 0 holds at every step's end. What stays is the drift of g within the steps,
    on rows of index 2 or more (on an index-1 row s is g).
    """
    return (math.isfinite(late_s) and math.isfinite(late_g) and late_s <= DRIFT_S * tol and late_g >= tol)


@dataclass(frozen=True)
class DriftRow:
    """A constraint row whose late max|g| stayed above tol while s converged."""

    name: str
    index: int
    late_g: float
    sources: tuple[str, ...] = ()  # the sources (subsystems without inputs) whose outputs it holds
    #: at a junction's equality row that compares efforts or flows: (junction, "momentum" | "displacement",
    #: the subsystems that decide the common variable), the outputs that would make it drift-free
    integral: tuple[str, str, tuple[str, ...]] | None = None


def _size(r: int) -> tuple[str, str]:
    """For index r: the sliding variable, and the size of the within-step drift it leaves on g."""
    if r == 2:
        return "s = g + lambda g'", "lambda * dt * |g''|"
    return f"s = (lambda d/dt + 1)^{r - 1} g", f"lambda^{r - 1} * dt * |g^({r})|"


def drift_advice(rows: Sequence[DriftRow], late_s: float, tol: float, lam: float, dt: float, coupling: str,
                 coupling_order: int, sources: Sequence[str] = ()) -> str:
    """What a completed run whose s converged while |g| did not (:func:`drifting`) shows, and what reduces it.

    With z held over a step, s = 0 is met at the step's ends while g moves within it, as the held z goes stale
    against what drives g (typically a source that varies in time); s = 0 at the end then leaves |g| of order
    lambda^(r-1) * dt * |g^(r)|. A smaller dt, a coupling that lets z vary over the step, or (at a junction's
    equality rows) outputs of the integrals of the compared variable reduce it; the convergence condition
    (Eq. 50) and the subsystems' stability have nothing to do with it.
    """
    worst = max(rows, key=lambda row: row.late_g) if rows else None
    r = worst.index if worst is not None else 2
    form, size = _size(r)
    late_g = worst.late_g if worst is not None else math.nan
    where = ", ".join(f"{row.name} (index {row.index}" + (f", {row.late_g:.3g}" if len(rows) > 1 else "") + ")"
                      for row in rows)
    text = (f"s has converged (late max|s| = {late_s:.3g}: s = 0 at every step's end) but g has not: late max|g| "
            f"= {late_g:.3g} > tol = {tol:g}" + (f" on {where}" if where else "") + ". ")
    driving = sorted({name for row in rows for name in row.sources}) or list(sources)
    by = (f"driven by the time-varying source{'s' if len(driving) > 1 else ''} {', '.join(driving)}" if driving
          else "driven by what varies within the step")
    scale = lam ** (r - 1) * dt
    text += ("That is neither the convergence condition (paper Eq. 50) failing nor the subsystems' stability: "
             f"it is the within-step drift of g on a row of index {r} {by}. {form} = 0 holds at the step ends "
             f"while g moves within the step, which leaves |g| of order {size} "
             f"({'lambda * dt' if r == 2 else f'lambda^{r - 1} * dt'} = {scale:.3g} here). ")
    cures = ["a smaller dt (|g| in proportion)"]
    if coupling == "hold":
        cures.append('coordinator.coupling = "iterate" or "extrapolate" (higher-order coupling: z follows a '
                     "polynomial over the step instead of being held; docs/algorithm.md, \"Coupling\")")
    elif coupling == "extrapolate":
        cures.append('coordinator.coupling = "iterate"' + (" or coupling_order = 2" if coupling_order < 2 else "")
                     + " (docs/algorithm.md, \"Coupling\")")
    elif coupling_order < 2:
        cures.append(f"coordinator.coupling_order = 2 (now {coupling_order}; docs/algorithm.md, \"Coupling\")")
    for row in rows:
        if row.integral is not None:
            junction, kind, providers = row.integral
            what = "effort" if kind == "momentum" else "flow"
            cures.append(f"for {row.name}, a {kind} output (the integral of the {what}) named on the bonds of "
                         f"junction {junction} that decide it ({', '.join(providers)}), so that its equality rows "
                         "compare integrals (drift-free rows)")
    shrinks = "with it" if r == 2 else f"as lambda^{r - 1}"
    cures.append(f"a smaller lambda (|g| in proportion, but ds/dz shrinks {shrinks})")
    return text + "What reduces it: " + "; ".join(cures[:-1]) + "; or " + cures[-1] + "."

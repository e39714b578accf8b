"""What a run shows, in the words the user reads: the advice on which parameter to change, and why.

The numerics and the runtime observe (the causes of a divergence as numbers, the rows whose g drifts, a
defect that grows, a budget that cannot hold); this module alone turns those facts into sentences, for the
summary's ``message`` and ``diagnosis`` and for the notes ``cosim run`` prints before step 0. Each function
takes facts and settings and returns text; none computes, sends or prints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config.resolved import CoordinatorParams
from ..numerics.control import Causes
from ..protocol import DescribeReply
from ..protocol.messages import MAX_ATTEMPTS
from .coupling import STABLE_RATIO, sources_that_cannot_repeat, startup_sweeps
from .plan import Plan
from .zquery import beyond_budget

__all__ = ["convergence_advice", "DriftRow", "drift_advice", "stability_note", "extrapolation_warning",
           "startup_note", "budget_notes"]


# -- a run that diverged or did not converge ------------------------------------------------------------
def convergence_advice(found: Causes | None, n: int, eps0: float, lam: float) -> str:
    """Which parameter to change, by the paper's convergence condition (Eq. 50), from what the run's last steps
    showed (:func:`~cosim_bus.numerics.control.causes`; None: no step was completed).

    Eq. 50 asks, roughly, that n eps0 exceed the drift of s per step (seen as Newton steps cut to eps0)
    and that the remnant |J^-1 R| stay below eps0 (else the update overshoots where s is nonlinear in z).
    A small |J| (it scales as lambda^(r-1)) makes both worse.
    """
    head = f"By the convergence condition (paper Eq. 50) with lambda = {lam:g}, n = {n}, eps0 = {eps0:g}: "
    if found is None:
        return head + ("raise n * eps0 if z cannot follow the drift of s, lower eps0 if the remnant |J^-1 R| "
                       "exceeds eps0, or raise lambda if J is too small")
    sat, rem, jac = found.saturated, found.remnant, found.jacobian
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
    return head + "; ".join(advice)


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


# -- the coupling forms --------------------------------------------------------------------------------
def stability_note(settings: CoordinatorParams, dt: float, growth: tuple[float, float, int] | None = None) -> str:
    """Why an extrapolated coupling may have diverged: lambda against dt (docs/algorithm.md gives the region),
    and how the connection defect grew (``growth``: first, last, over how many steps)."""
    ratio = settings.lam / dt
    need = STABLE_RATIO[settings.coupling_order]
    return (f"coupling = \"extrapolate\" feeds the connection defect back through its polynomial and was stable "
            f"on the paper's cases only for lambda >= {need:g} dt at order {settings.coupling_order} (here lambda / "
            f"dt = {ratio:.3g}; docs/algorithm.md, \"Coupling\"); use coupling = \"iterate\", raise lambda or "
            "lower dt") + (f"; the connection defect |z_(k+1) - z given at t_(k+1)| went from {growth[0]:.3g} to "
                           f"{growth[1]:.3g} over the last {growth[2]} steps" if growth else "")


def extrapolation_warning(settings: CoordinatorParams, dt: float) -> str:
    """A line for the start of a run whose extrapolated coupling lies outside the measured stable region."""
    if settings.coupling != "extrapolate" or settings.lam / dt >= STABLE_RATIO[settings.coupling_order]:
        return ""
    return "warning: " + stability_note(settings, dt)


def startup_note(settings: CoordinatorParams, plan: Plan, descriptions: Mapping[str, DescribeReply]) -> str:
    """A line for the start of an iterated run of order >= 3 that cannot start up over parts of its first step
    (a source that cannot repeat steps, or no room for the sweeps under the protocol's attempts): its first
    step's polynomial is then linear, which caps the scheme's order at 3 ("" when it can start up, and for
    order 2, third order either way)."""
    if settings.coupling != "iterate" or settings.coupling_order < 3:
        return ""
    stuck = sources_that_cannot_repeat(plan, descriptions)
    if stuck:
        why = (f"{'sources' if len(stuck) > 1 else 'source'} {', '.join(stuck)} cannot repeat steps (no save_state / "
               "restore_state)")
    elif startup_sweeps(settings) < 1:
        why = (f"coordinator.coupling_max_passes = {settings.coupling_max_passes} leaves its sweeps no room under "
               f"the {MAX_ATTEMPTS} attempts a step may take")
    else:
        return ""
    return (f"note: iterate's first step has no start-up over parts of it: {why}; its polynomial is linear, so the "
            f"scheme is third order at most, whatever coupling_order (docs/algorithm.md, \"Coupling\")")


# -- budgets ----------------------------------------------------------------------------------------------
def budget_notes(plan: Plan, settings: CoordinatorParams, descriptions: Mapping[str, Any]) -> list[str]:
    """One line per subsystem whose announced budget shapes the run: queried exactly instead of by windows,
    or fewer z-queries per step than the exact form's n fast iterations may ask for (with what to change)."""
    reach = settings.n * settings.eps0
    lines = []
    for sp in plan.subsystems:
        caps = descriptions[sp.name].capabilities
        if not sp.queried or (caps.max_queries_per_step is None and caps.max_window is None):
            continue
        linked = int(np.count_nonzero(np.any(sp.Gy != 0, axis=0)))
        why = beyond_budget(sp, reach, caps, linked) if settings.zquery == "window" else ""
        if why:
            lines.append(f"subsystem {sp.name}: exact z-queries, no windows: {why}")
        exact = settings.zquery == "exact" or bool(why) or not (1 <= len(sp.fd_columns) + linked <= 8)
        # an analytic Jacobian counts one z-query per input, as a difference per input would
        per_point = 1 + len(sp.inputs) if sp.analytic else 1 + 2 * len(sp.fd_columns)
        cap = caps.max_queries_per_step
        if exact and cap is not None and (settings.n + 1) * per_point > cap:
            fits = cap // per_point - 1
            advice = f"lower coordinator.n to {fits}" if fits >= 1 else "ask its supplier for a larger budget"
            lines.append(f"subsystem {sp.name} answers {cap} z-queries per step at most, and a step with n = "
                         f"{settings.n} fast iterations may ask for {(settings.n + 1) * per_point}: if the run "
                         f"stops over budget, {advice}"
                         + ("" if sp.analytic else f" (or give it an analytic Jacobian: {1 + len(sp.inputs)} z-queries "
                                                   "per iteration)"))
        if settings.coupling == "iterate" and caps.max_queries_per_step is not None and sp.inputs:
            lines.append(f"subsystem {sp.name} answers {caps.max_queries_per_step} z-queries per step at most, and "
                         "coupling = \"iterate\" repeats each step (about 3 passes, more in its first step), every "
                         "pass's z-queries counting against the same step's budget: if the run stops over budget, "
                         "use coordinator.coupling = \"extrapolate\" or ask its supplier for a larger budget")
    return lines

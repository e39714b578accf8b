"""The z-query forms: how y^(q) at trial z reaches the coordinator (docs/algorithm.md, section 6).

A z-query asks a subsystem for y^(q) at trial inputs at its current state. In the exact form each trial
is asked for: :func:`stencil` gives the rows (the point itself, and the central-difference pairs for
ds/dz where the subsystem's own Jacobian is not used) and :func:`absorb` checks a reply against them and
stores its values. In the window form a reply carries y^(q) over a window of inputs as a series, and
:class:`Windows` keeps the windows and reads them at trial z.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import CoordinatorParams
from ..errors import NonFiniteOutputError, SubsystemError
from ..numerics import chebyshev
from ..protocol import Capabilities, WindowFit
from ..subsystem import derivative_name
from .plan import Plan, SubsystemPlan

__all__ = ["stencil", "absorb", "check_finite", "beyond_budget", "box_problems", "Window",
           "Windows"]

FloatArray = NDArray[np.float64]


def stencil(sp: SubsystemPlan, u: FloatArray, h: FloatArray, jacobian: bool) -> list[list[float]]:
    """Rows of trial inputs: u, then u +- h_l Gz e_l for each finite-difference column l (unless the
    subsystem's own Jacobian is used, or none is wanted)."""
    rows = [u]
    if jacobian and not sp.analytic:
        for col in sp.fd_columns:
            du = sp.Gz[:, col] * h[col]
            rows += [u + du, u - du]
    return [r.tolist() for r in rows]


def absorb(sp: SubsystemPlan, top: list[list[float]], jac: list[list[list[float]]], jacobian: bool,
           h: FloatArray, T: FloatArray, dTdz: FloatArray | None, step: int) -> None:
    """Store one subsystem's top values from a reply to its :func:`stencil` into T (m,), and its rows of
    dT/dz into ``dTdz`` (m, p) when the Jacobian was asked for.

    Raises
    ------
    SubsystemError
        When the reply's shapes do not fit the request (code ``bad_size``).
    NonFiniteOutputError
        When a value is NaN or infinite, naming the output.
    """
    n_out = len(sp.outputs)
    expected = 1 + (2 * len(sp.fd_columns) if jacobian and not sp.analytic else 0)
    vals = np.asarray(top, dtype=float)
    if vals.shape != (expected, n_out):
        raise SubsystemError(f"subsystem {sp.name} returned top values of shape {vals.shape}, expected "
                             f"{(expected, n_out)}", subsystem=sp.name, step=step, code="bad_size")
    check_finite(vals, sp, "y^(q) (top)", step)
    T[sp.out_slice] = vals[0]
    if jacobian and dTdz is not None:
        if sp.analytic:
            J = np.asarray(jac, dtype=float)
            if J.shape[:1] != (1,) or J.shape[1:] != (n_out, len(sp.inputs)):
                raise SubsystemError(f"subsystem {sp.name} returned a Jacobian of shape {J.shape}",
                                     subsystem=sp.name, step=step, code="bad_size")
            check_finite(J, sp, "d y^(q) / d u", step)
            dTdz[sp.out_slice] = J[0] @ sp.Gz
        else:
            for a, col in enumerate(sp.fd_columns):
                dTdz[sp.out_slice, col] = (vals[1 + 2 * a] - vals[2 + 2 * a]) / (2.0 * h[col])



def check_finite(values: FloatArray, sp: SubsystemPlan, what: str, step: int) -> None:
    """Stop the run, naming the subsystem and the output, if ``values`` holds NaN or an infinity.

    ``values`` is a subsystem's derivative block (its outputs' y..y^(q-1), concatenated), or rows of
    y^(q) (one column per output), or Jacobian or window blocks (named by ``what`` alone).
    """
    if np.all(np.isfinite(values)):
        return
    bad = []
    if values.ndim == 1 and values.size == sum(sp.orders):  # y..y^(q-1) of each output
        off = 0
        for name, q in zip(sp.outputs, sp.orders):
            for k in range(q):
                if not np.isfinite(values[off + k]):
                    bad.append(f"{derivative_name(name, k)} = {values[off + k]}")
            off += q
    elif values.ndim == 2 and values.shape[1] == len(sp.outputs):  # rows of y^(q)
        for j, (name, q) in enumerate(zip(sp.outputs, sp.orders)):
            col = values[:, j]
            if not np.all(np.isfinite(col)):
                bad.append(f"{name}^({q}) = {col[~np.isfinite(col)][0]}")
    detail = ", ".join(bad) if bad else f"{values.ravel().tolist()}"
    raise NonFiniteOutputError(f"subsystem {sp.name} returned a non-finite value in {what}: {detail}; "
                               "check its model and integrator at this state",
                               step=step, subsystem=sp.name)



def beyond_budget(sp: SubsystemPlan, reach: float, caps: Capabilities | None, linked: int = 0) -> str:
    """Why the extraction budget a subsystem announced cannot hold its windows ("" if it can): a window's fit
    takes (START_DEGREE + 1)^p samples at least. (A window wider than the supplier's --max-window cannot
    arise: :func:`box_problems` refuses before step 0 a fast loop that reaches beyond it.)"""
    if caps is None:
        return ""
    need = (chebyshev.START_DEGREE + 1) ** (len(sp.fd_columns) + linked)
    if caps.max_queries_per_step is not None and caps.max_queries_per_step < need:
        return (f"a window takes {need} samples or more, and it answers {caps.max_queries_per_step} z-queries per "
                "step at most")
    return ""


def box_problems(plan: Plan, settings: CoordinatorParams, descriptions: Mapping[str, Any]) -> list[str]:
    """The subsystems whose supplier answers y^(q) only near the inputs of the last step (``--max-window`` W)
    while the coordinator's steps may move their inputs farther: each with what to lower (before step 0)."""
    reach = settings.n * settings.eps0
    out = []
    for sp in plan.subsystems:
        caps = descriptions[sp.name].capabilities
        if not sp.queried or caps.max_window is None or not sp.Gz.size:
            continue
        moves = np.sum(np.abs(sp.Gz), axis=1) * reach  # how far a step's fast loop may move each input
        i = int(np.argmax(moves))
        if moves[i] > caps.max_window * (1 + 1e-12):
            gain = float(np.sum(np.abs(sp.Gz[i])))
            fits = caps.max_window / gain if gain else 0.0
            out.append(f"subsystem.{sp.name}: it answers y^(q) only within {caps.max_window:g} of the inputs of "
                       f"the last step (its supplier's --max-window), and the coordinator's fast loop may move "
                       f"its input {sp.inputs[i]!r} by {moves[i]:.6g} (n * eps0 = {reach:g}"
                       + (f" times the links' gains {gain:g}" if gain != 1 else "") + "): lower coordinator.eps0 "
                       f"to {fits / settings.n:.6g} (or n * eps0 to {fits:.6g}), or ask the supplier for a wider "
                       "--max-window")
    return out


# |d y^(q) / d theta| at or below this times max(1, |y^(q)|) is round-off of a window series.
_GRAD_NOISE = 256 * np.finfo(float).eps


@dataclass(slots=True)
class Window:
    """A subsystem's y^(q) over z in center +- half (its boundary columns), as Chebyshev coefficients.

    For a subsystem whose inputs also take linked outputs (ordinary links), the window's further axes are
    those outputs (their values at the new state, not known when the step was sent): ``center`` and
    ``half`` then hold the z columns followed by the linked outputs. A window fitted once they are known
    has no such axes and holds for those values only (``fixed_y``).
    """

    coeffs: FloatArray  # (n_out, d + 1, ...)
    center: FloatArray
    half: FloatArray
    # one boundary variable: the same window on Python floats (one coefficient list per output)
    series: tuple[list[float], ...] = ()
    c0: float = 0.0
    h0: float = 1.0
    fixed_y: FloatArray | None = None  # the linked outputs a window without their axes holds for


class Windows:
    """The window form of the z-query (``zquery = "window"``, docs/algorithm.md section 6): which subsystems
    get a window, how wide, the windows in hand, and y^(q) and its gradient read off them.

    A step reply (or an exact z-query's reply) carries y^(q) over a window of inputs as a Chebyshev series;
    :meth:`take` keeps it, :meth:`evaluate` reads it at trial z. Widths follow the recent moves of z (and
    the recent prediction errors of linked outputs), and narrow after a fit that did not converge.
    In the exact form (or for a subsystem that cannot have one) no window is asked for: :attr:`names` is
    empty and :meth:`evaluate` always answers False.

    Parameters
    ----------
    plan
        The run's plan.
    settings
        ``[coordinator]``: zquery, n, eps0, window_tol, window_max_samples, window_growth.
    dt
        The macro step, s.
    queried
        The subsystems whose y^(q) the coordinator needs.
    """

    def __init__(self, plan: Plan, settings: CoordinatorParams, dt: float,
                 queried: Sequence[SubsystemPlan], budgets: Mapping[str, Capabilities] | None = None) -> None:
        self.reach = settings.n * settings.eps0  # every trial z of a step lies within this of its start
        self.tol, self.samples, self.growth = settings.window_tol, settings.window_max_samples, settings.window_growth
        self.dt = dt
        self.orders = plan.orders
        # where y' of each output sits among the derivatives (for outputs of order >= 2)
        self.y1_from_d = np.concatenate([[0], np.cumsum(plan.orders)])[:-1].astype(np.intp) + 1
        self.cols = {sp.name: np.asarray(sp.fd_columns, dtype=np.intp) for sp in plan.subsystems}
        # inputs linked to outputs of order >= 1 (which do not depend on z at the new state) get axes for them
        self.ycols = {sp.name: np.flatnonzero(np.any(sp.Gy != 0, axis=0)) for sp in plan.subsystems}
        eligible = [sp for sp in queried if settings.zquery == "window"
                    and 1 <= len(sp.fd_columns) + len(self.ycols[sp.name]) <= 8
                    and bool(np.all(plan.orders[self.ycols[sp.name]] >= 1))]
        #: subsystems whose supplier's budget cannot hold their windows: queried exactly, and why
        caps = budgets or {}
        self.limited = {sp.name: why for sp in eligible
                        if (why := beyond_budget(sp, self.reach, caps.get(sp.name), len(self.ycols[sp.name])))}
        self.windowed = [sp for sp in eligible if sp.name not in self.limited]
        self.names = {sp.name for sp in self.windowed}
        self.linked = any(len(self.ycols[sp.name]) for sp in self.windowed)
        self.windows: dict[str, Window] = {}
        self.degree: dict[str, int] = {}  # where each subsystem's next window fit starts
        self.cap = np.full(len(plan.boundary), self.reach)  # widest window that fitted lately
        self.narrowed = False  # whether some cap is below the reach
        self.recent_dz: list[FloatArray] = []  # |z_(k+1) - start| of the last steps
        self.recent_dy: list[FloatArray] = []  # |y_(k+1) - its prediction| of the last steps
        self.y_pred: FloatArray | None = None  # the first pass's prediction of the linked outputs
        self.wy_first = np.zeros(len(plan.outputs))  # ... and the windows' half-widths along them
        self.fallbacks = 0  # round trips of exact z-queries made because a window did not serve
        # one boundary variable and every queried subsystem windowed (by z alone): the fast loop on floats
        self.scalar = len(plan.boundary) == 1 and bool(self.windowed) and len(self.windowed) == len(queried) \
            and not self.linked
        self.sz = float(plan.maps.Sz[0, 0]) if self.scalar else 0.0
        self.scalar_terms = [(sp, plan.maps.St[0, sp.out_slice].tolist()) for sp in self.windowed] \
            if self.scalar else []
        self.scalar_last: list[tuple[slice, list[float], list[float]]] = []  # T and dT/dz at the last trial z
        self.scalar_grad: list[tuple[slice, list[float], list[float]]] = []  # ... at the last one with dT/dz

    #: what the windows keep between two steps
    STATE = ("windows", "degree", "cap", "narrowed", "recent_dz", "recent_dy", "y_pred", "wy_first", "fallbacks",
             "scalar_last", "scalar_grad")

    def state_between_steps(self) -> dict[str, Any]:
        """The windows' state between two steps (for a coordinator that resumes); each window as the tuple of
        its fields (plain values and arrays: no class of ours in the checkpoint)."""
        state = {name: getattr(self, name) for name in self.STATE}
        state["windows"] = {n: tuple(getattr(w, f.name) for f in dataclasses.fields(Window))
                            for n, w in self.windows.items()}
        return state

    def load_state_between_steps(self, saved: dict[str, Any]) -> None:
        for name in self.STATE:
            setattr(self, name, saved[name])
        self.windows = {n: Window(*fields) for n, fields in saved["windows"].items()}

    # widths -----------------------------------------------------------------------------------------
    def halfwidths(self, z: FloatArray) -> FloatArray:
        """Half-width of the window per boundary variable: the reachable n*eps0, or less after calm steps."""
        reach = np.full(len(z), self.reach)
        w = reach
        if self.recent_dz:
            moved = functools.reduce(np.maximum, self.recent_dz)  # |z_(j+1) - z_j| of the last steps
            floor = 1e-6 * np.maximum(1.0, np.abs(z))
            w = np.minimum(reach, np.maximum(self.growth * moved, floor))
        return np.minimum(w, self.cap) if self.narrowed else w

    def predicted_outputs(self, y: FloatArray, d: FloatArray, T: FloatArray) -> FloatArray:
        """y_(k+1) as predicted when step k is sent: y_k + dt y'_k (y' from the derivatives, or y^(q) = T for
        outputs of order 1)."""
        rate = np.where(self.orders >= 2, d[np.minimum(self.y1_from_d, max(len(d) - 1, 0))], T) if d.size else T
        return y + self.dt * np.where(self.orders >= 1, rate, 0.0)

    def y_halfwidths(self, y_pred: FloatArray, y: FloatArray) -> FloatArray:
        """Half-width of the windows along each linked output: a few times the recent prediction errors
        (before any, the predicted change from ``y`` itself)."""
        floor = 1e-6 * np.maximum(1.0, np.abs(y_pred))
        if not self.recent_dy:
            return np.maximum(self.dt * np.abs(y_pred - y), floor)
        return np.maximum(self.growth * functools.reduce(np.maximum, self.recent_dy), floor)

    def learn(self, moved: FloatArray, y: FloatArray) -> None:
        """A step was kept: z moved by ``moved`` from where its fast loop started, the outputs are ``y``."""
        self.recent_dz = [*self.recent_dz[-2:], moved]
        if self.y_pred is not None:
            self.recent_dy = [*self.recent_dy[-2:], np.abs(y - self.y_pred)]

    # windows ----------------------------------------------------------------------------------------
    def spec(self, sp: SubsystemPlan, u: FloatArray, w: FloatArray, wy: FloatArray | None = None) -> dict[str, Any]:
        """The fields of a :class:`WindowSpec` around inputs ``u`` with half-widths ``w`` (for ``pack``), and
        ``wy`` along the linked outputs of ``sp`` (when they are not known yet)."""
        axes = [(sp.Gz[:, col] * w[col]).tolist() for col in sp.fd_columns]
        if wy is not None:
            axes += [(sp.Gy[:, j] * wy[j]).tolist() for j in self.ycols[sp.name]]
        return {"center": u.tolist(), "axes": axes, "tol": self.tol, "max_samples": self.samples,
                "degree": self.degree.get(sp.name, chebyshev.START_DEGREE)}

    def take(self, sp: SubsystemPlan, fit: WindowFit | None, z: FloatArray, w: FloatArray, step: int,
             yc: FloatArray | None = None, wy: FloatArray | None = None, fixed_y: FloatArray | None = None) -> bool:
        """Keep a converged window of subsystem ``sp``; False when it must be queried exactly instead.

        ``yc`` and ``wy``: the window also spans the linked outputs of ``sp`` (centers, half-widths);
        ``fixed_y``: it holds for these values of them only."""
        self.windows.pop(sp.name, None)
        cols = self.cols[sp.name]
        ycols = self.ycols[sp.name]
        spans_y = yc is not None and wy is not None and len(ycols) > 0
        if fit is None or not fit.converged:
            # too wide for the sample budget (or a pole inside): narrower windows from now on
            self.cap[cols] = np.minimum(self.cap[cols], w[cols] / 2)
            self.narrowed = True
            return False
        if self.narrowed:  # a converged fit: let the windows widen again, up to the reachable n * eps0
            self.cap[cols] = np.minimum(self.reach, 2.0 * self.cap[cols])
            self.narrowed = bool((self.cap < self.reach).any())
        shape = (len(sp.outputs), *((fit.degree + 1,) * (len(cols) + (len(ycols) if spans_y else 0))))
        values = fit.coefficients
        if len(values) != math.prod(shape):
            raise SubsystemError(f"subsystem {sp.name} returned {len(values)} window coefficients, expected "
                                 f"{math.prod(shape)}", subsystem=sp.name, step=step, code="bad_size")
        coeffs = np.asarray(values, dtype=float)
        if not all(map(math.isfinite, values)):
            check_finite(coeffs, sp, "the window series of y^(q)", step)
        coeffs = coeffs.reshape(shape)
        self.degree[sp.name] = chebyshev.next_start_degree(coeffs, self.tol)
        if spans_y:
            assert yc is not None and wy is not None
            self.windows[sp.name] = Window(coeffs, np.concatenate([z[cols], yc[ycols]]),
                                           np.concatenate([w[cols], wy[ycols]]))
        elif len(cols) == 1 and not len(ycols):
            self.windows[sp.name] = Window(coeffs, z[cols], w[cols], tuple(coeffs.tolist()), float(z[cols[0]]),
                                           float(w[cols[0]]))
        else:
            self.windows[sp.name] = Window(coeffs, z[cols], w[cols],
                                           fixed_y=fixed_y[ycols].copy() if fixed_y is not None and len(ycols)
                                           else None)
        return True

    def evaluate(self, sp: SubsystemPlan, z: FloatArray, T: FloatArray, dTdz: FloatArray | None,
                 y: FloatArray) -> bool:
        """T (and dT/dz) of ``sp`` at z (and the linked outputs y) from its window, written into ``T`` and
        ``dTdz``; False if they lie outside it (or ``sp`` has none)."""
        win = self.windows.get(sp.name)
        if win is None:
            return False
        cols = self.cols[sp.name]
        ycols = self.ycols[sp.name]
        if len(ycols) and win.fixed_y is None:
            theta = (np.concatenate([z[cols], y[ycols]]) - win.center) / win.half
        else:
            if win.fixed_y is not None and not np.array_equal(win.fixed_y, y[ycols]):
                return False
            theta = (z[cols] - win.center) / win.half
        if float(np.abs(theta).max()) > 1.0 + 1e-12:
            return False
        value, grad = chebyshev.evaluate(win.coeffs, theta)
        T[sp.out_slice] = value
        if dTdz is not None:
            # a gradient at round-off of the values is a y^(q) that does not depend on z: make it 0, so
            # that a singular J is seen as such and not inverted as noise
            grad[np.abs(grad) <= _GRAD_NOISE * np.maximum(1.0, np.abs(value))[:, None]] = 0.0
            block = np.zeros((len(sp.outputs), len(z)))
            block[:, cols] = grad[:, : len(cols)] / win.half[: len(cols)]
            dTdz[sp.out_slice] = block
        return True

    # one boundary variable, on floats ---------------------------------------------------------------
    def scalar_s(self, zeta: float, s_free: float) -> tuple[float, float] | None:
        """s and J = ds/dz at z = zeta from the windows (one boundary variable), on floats; None if zeta lies
        outside a window. The top values at zeta are kept in ``scalar_last`` (T is set from them by
        :meth:`commit_scalar`, once, after the fast loop)."""
        s, J = s_free + self.sz * zeta, self.sz
        last = []
        for sp, weights in self.scalar_terms:
            win = self.windows.get(sp.name)
            if win is None:
                return None
            theta = (zeta - win.c0) / win.h0
            if abs(theta) > 1.0 + 1e-12:
                return None
            theta = min(1.0, max(-1.0, theta))
            values, slopes = [], []
            for weight, series in zip(weights, win.series):
                value, slope = chebyshev.evaluate_scalar(series, theta)
                if abs(slope) <= _GRAD_NOISE * max(1.0, abs(value)):
                    slope = 0.0  # round-off of the series: y^(q) does not depend on z (see evaluate)
                slope /= win.h0
                s += weight * value
                J += weight * slope
                values.append(value)
                slopes.append(slope)
            last.append((sp.out_slice, values, slopes))
        self.scalar_last = last
        return s, J

    def commit_scalar(self, T: FloatArray) -> None:
        """Set T to the top values of the last :meth:`scalar_s`."""
        for sl, values, _ in self.scalar_last:
            T[sl] = values
        self.scalar_last = []

    def scalar_dTdz(self, m: int) -> FloatArray:
        """dT/dz (m, 1) of the last evaluation (for naming the culprits of a singular J)."""
        dTdz = np.zeros((m, 1))
        for sl, _, slopes in self.scalar_grad:
            dTdz[sl, 0] = slopes
        return dTdz

"""What the z-query forms share: the rows of trial inputs a subsystem is asked at, and reading its answers.

A z-query asks a subsystem for y^(q) at trial inputs at its current state (docs/algorithm.md, section 6).
:func:`stencil` gives the rows (the point itself, and the central-difference pairs for ds/dz where the
subsystem's own Jacobian is not used); :func:`absorb` checks a reply against them and stores its values.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import NonFiniteOutputError, SubsystemError
from ..subsystem import derivative_name
from .plan import SubsystemPlan

__all__ = ["stencil", "absorb", "check_finite"]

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


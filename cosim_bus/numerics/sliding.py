"""Constraints, their DAE index and the sliding variable (docs/algorithm.md §2-3), as linear maps.

The coordinator only ever sees outputs. Stacking them into two vectors makes every quantity a matrix
product:

* ``d`` — the z-free derivatives: for each output j (in a fixed global order), y_j, y_j', ..., y_j^(q_j-1),
  concatenated (``q_j`` entries per output, so an output of order 0 contributes nothing);
* ``T`` — the top derivatives y_j^(q_j), one entry per output, evaluated at a trial z.

Then, for p constraints g_i = b0_i + sum_j B_ij y_j + sum_l C_il z_l of index r_i,

    s = s0 + Sd @ d + St @ T(z) + Sz @ z,        g = g0 + Gd @ d + Gt @ T(z) + Gz @ z

with s_i = sum_{k<r_i} C(r_i-1, k) lambda^k g_i^(k). Only ``St @ T`` depends on z through the subsystems.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb

import numpy as np
from numpy.typing import NDArray

__all__ = ["ConstraintMaps", "build_constraint_maps", "dae_index", "sliding_weights", "derivative_offsets"]

FloatArray = NDArray[np.float64]


def sliding_weights(r: int, lam: float) -> FloatArray:
    """Weights of (lambda d/dt + 1)^(r-1): ``w[k] = C(r-1, k) lambda^k`` for k = 0..r-1.

    Parameters
    ----------
    r : int
        Index of the constraint, r >= 1.
    lam : float
        Time constant lambda > 0 of the sliding surface, in seconds.
    """
    if r < 1:
        raise ValueError(f"index r must be >= 1, got {r}")
    return np.array([comb(r - 1, k) * lam**k for k in range(r)], dtype=float)


def dae_index(explicit_z: bool, orders: Sequence[int]) -> int:
    """Index of one constraint: 1 if z appears explicitly, else 1 + the least relative order.

    Parameters
    ----------
    explicit_z : bool
        True when some C_il is non-zero.
    orders : sequence of int
        Relative orders q_j of the outputs in the constraint whose subsystem takes a boundary input.

    Raises
    ------
    ValueError
        When z appears neither explicitly nor through any output: the constraint cannot be enforced.
    """
    if explicit_z:
        return 1
    if not orders:
        raise ValueError("the constraint depends on no boundary variable")
    return 1 + min(orders)


def derivative_offsets(orders: Sequence[int] | NDArray[np.intp]) -> NDArray[np.intp]:
    """Start of each output's block in the derivative vector ``d`` (length ``len(orders) + 1``)."""
    return np.concatenate([[0], np.cumsum(np.asarray(orders, dtype=np.intp))]).astype(np.intp)


@dataclass(frozen=True)
class ConstraintMaps:
    """The linear maps from (d, T, z) to s and g. Shapes: p constraints, nd derivatives, m outputs."""

    index: NDArray[np.intp]  # (p,)
    s0: FloatArray  # (p,)
    Sd: FloatArray  # (p, nd)
    St: FloatArray  # (p, m)
    Sz: FloatArray  # (p, p)
    g0: FloatArray  # (p,)
    Gd: FloatArray  # (p, nd)
    Gt: FloatArray  # (p, m)
    Gz: FloatArray  # (p, p)

    def s(self, d: FloatArray, T: FloatArray, z: FloatArray) -> FloatArray:
        """Sliding variable s (p,) at derivatives d (nd,), top values T (m,) and boundary values z (p,)."""
        return self.s0 + self.Sd @ d + self.St @ T + self.Sz @ z

    def g(self, d: FloatArray, T: FloatArray, z: FloatArray) -> FloatArray:
        """Constraint values g (p,)."""
        return self.g0 + self.Gd @ d + self.Gt @ T + self.Gz @ z

    def s_free(self, d: FloatArray) -> FloatArray:
        """The part of s that depends on neither z nor T, formed once per step (Table 1, before point B)."""
        return self.s0 + self.Sd @ d

    def jacobian(self, dT_dz: FloatArray) -> FloatArray:
        """J = ds/dz (p, p) from the derivative of the top values dT/dz (m, p)."""
        return self.Sz + self.St @ dT_dz


def build_constraint_maps(
    b0: FloatArray,
    B: FloatArray,
    C: FloatArray,
    orders: Sequence[int],
    driven: Sequence[bool],
    lam: float,
) -> ConstraintMaps:
    """Compile p linear constraints into the maps of :class:`ConstraintMaps`.

    Parameters
    ----------
    b0 : (p,) array
        Constant terms.
    B : (p, m) array
        Output coefficients, one column per output in the global output order.
    C : (p, p) array
        Explicit boundary-variable coefficients.
    orders : (m,) ints
        Relative order q_j of every output.
    driven : (m,) bools
        Whether output j's subsystem takes a boundary input (only those outputs set the index).
    lam : float
        Sliding-surface time constant lambda > 0.

    Raises
    ------
    ValueError
        If a constraint depends on no boundary variable, or uses an output of order q_j < r_i - 1 (its
        subsystem does not expose the derivative the index needs). The caller names the culprits first.
    """
    b0 = np.asarray(b0, dtype=float)
    B = np.atleast_2d(np.asarray(B, dtype=float))
    C = np.atleast_2d(np.asarray(C, dtype=float))
    q = np.asarray(orders, dtype=np.intp)
    p, m = B.shape
    if C.shape != (p, p) or b0.shape != (p,) or q.shape != (m,) or len(driven) != m:
        raise ValueError("inconsistent shapes of b0, B, C, orders")
    off = derivative_offsets(q)
    nd = int(off[-1])
    index = np.zeros(p, dtype=np.intp)
    Sd, St, Gd, Gt = np.zeros((p, nd)), np.zeros((p, m)), np.zeros((p, nd)), np.zeros((p, m))
    for i in range(p):
        used = np.flatnonzero(B[i])
        r = dae_index(bool(np.any(C[i] != 0)), [int(q[j]) for j in used if driven[int(j)]])
        index[i] = r
        w = sliding_weights(r, lam)
        for j in used:
            if q[j] < r - 1:
                raise ValueError(f"constraint {i} of index {r} uses output {j} of order {q[j]} < {r - 1}")
            for k in range(r):
                if k < q[j]:
                    Sd[i, off[j] + k] += w[k] * B[i, j]
                else:  # k == q[j]: the z-dependent top derivative
                    St[i, j] += w[k] * B[i, j]
            if q[j] >= 1:
                Gd[i, off[j]] += B[i, j]
            else:
                Gt[i, j] += B[i, j]
    return ConstraintMaps(
        index=index, s0=b0.copy(), Sd=Sd, St=St, Sz=C.copy(), g0=b0.copy(), Gd=Gd, Gt=Gt, Gz=C.copy()
    )

"""A linear time-invariant subsystem, x' = A x + B u, y = C x + D u, as a supplier would ship it.

Useful for linear test systems and as a template. The relative order of output i is 0 if row i of D is
non-zero, else the least k >= 1 with C_i A^(k-1) B != 0 (n, the state size, if no derivative depends
on u). Then y^(k) = C_i A^k x for k < q and y^(q) = C_i A^q x + C_i A^(q-1) B u.

Parameters: ``A`` (n x n), ``B`` (n x nu), ``C`` (ny x n), ``D`` (ny x nu, default 0), ``x0`` (n),
``inputs`` and ``outputs`` (port names, default u1.. and y1..), ``integrator`` (euler, heun, rk4).

The inputs are read at the integrator's stage times, so they may vary over the step (polynomial inputs);
the state x is saved and restored.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from cosim_bus import Description, Inputs, Output, Subsystem
from cosim_bus.integrators import get_integrator
from cosim_bus.subsystem import MAX_INPUT_ORDER


class LTI(Subsystem):
    """Linear state-space model with its relative orders derived from (A, B, C, D)."""

    def __init__(
        self,
        A: Sequence[Sequence[float]] = ((0.0,),),
        B: Sequence[Sequence[float]] = ((1.0,),),
        C: Sequence[Sequence[float]] = ((1.0,),),
        D: Sequence[Sequence[float]] | None = None,
        x0: Sequence[float] | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        integrator: str = "euler",
    ) -> None:
        self._A = np.atleast_2d(np.array(A, dtype=float))
        self._B = np.atleast_2d(np.array(B, dtype=float))
        self._C = np.atleast_2d(np.array(C, dtype=float))
        n, nu, ny = self._A.shape[0], self._B.shape[1], self._C.shape[0]
        self._D = np.zeros((ny, nu)) if D is None else np.atleast_2d(np.array(D, dtype=float))
        if self._A.shape != (n, n) or self._B.shape[0] != n or self._C.shape[1] != n:
            raise ValueError(f"A must be n x n, B n x nu, C ny x n; got {self._A.shape}, {self._B.shape}, "
                             f"{self._C.shape}")
        if self._D.shape != (ny, nu):
            raise ValueError(f"D must be {ny} x {nu}, got {self._D.shape}")
        self._x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
        if self._x.shape != (n,):
            raise ValueError(f"x0 must hold {n} values, got {self._x.size}")
        self._inputs = list(inputs) if inputs is not None else [f"u{i + 1}" for i in range(nu)]
        self._outputs = list(outputs) if outputs is not None else [f"y{i + 1}" for i in range(ny)]
        if len(self._inputs) != nu or len(self._outputs) != ny:
            raise ValueError(f"give {nu} input and {ny} output names")
        self._integrate = get_integrator(integrator)
        # relative orders and the rows C_i A^k used by derivatives() and top()
        self._orders: list[int] = []
        self._rows: list[list[np.ndarray]] = []
        for i in range(ny):
            ci = self._C[i]
            rows = [ci]
            if np.any(self._D[i] != 0):
                q = 0
            else:
                q = n
                for k in range(1, n + 1):
                    if np.any(rows[-1] @ self._B != 0):
                        q = k
                        break
                    rows.append(rows[-1] @ self._A)
                else:
                    rows.append(rows[-1] @ self._A)
            while len(rows) < q + 1:
                rows.append(rows[-1] @ self._A)
            self._orders.append(q)
            self._rows.append(rows[: q + 1])

    def describe(self) -> Description:
        return Description(
            inputs=self._inputs, outputs=[Output(o, q) for o, q in zip(self._outputs, self._orders)],
            input_order=MAX_INPUT_ORDER if self._inputs else 0,
        )

    def _u(self, u: Mapping[str, float]) -> np.ndarray:
        return np.array([u[name] for name in self._inputs], dtype=float)

    def step(self, t: float, dt: float, u: Inputs) -> None:
        inputs = u if isinstance(u, Inputs) else Inputs(u, t)  # a plain mapping: held
        self._x = self._integrate(lambda tau, x: self._A @ x + self._B @ self._u(inputs.at(tau)), t, self._x, dt)

    def save_state(self) -> bytes:
        return self._x.tobytes()

    def restore_state(self, data: bytes) -> None:
        self._x = np.frombuffer(data, dtype=float).copy()

    def derivatives(self) -> dict[str, list[float]]:
        return {o: [float(r @ self._x) for r in rows[:q]]
                for o, q, rows in zip(self._outputs, self._orders, self._rows)}

    def _gain(self, i: int) -> np.ndarray:
        q = self._orders[i]
        return self._D[i] if q == 0 else self._rows[i][q - 1] @ self._B

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        uv = self._u(u)
        return {o: float(self._rows[i][self._orders[i]] @ self._x + self._gain(i) @ uv)
                for i, o in enumerate(self._outputs)}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {o: {name: float(g) for name, g in zip(self._inputs, self._gain(i))}
                for i, o in enumerate(self._outputs)}

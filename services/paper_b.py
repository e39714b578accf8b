"""Subsystem B of the seed paper's numerical example (Gu & Asada 2004, Sec. 6.1), as its supplier ships it.

Model (kept private; only y, y' and y'' at trial inputs leave this process)::

    x1' = x2
    x2' = -x1 - 2 x2 - x3 + u
    x3' =  x1 + x2 - u
    y   = x1                      relative order 2: y'' = -x1 - 2 x2 - x3 + u

Parameters: ``x0`` (3 floats), ``integrator`` in {"euler", "heun", "rk4"}.

Serve it with ``cosim serve services/paper_b.py:SubsystemB --name B``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from cosim_bus import Description, Inputs, Subsystem
from cosim_bus.integrators import get_integrator
from cosim_bus.subsystem import MAX_INPUT_ORDER


class SubsystemB(Subsystem):
    """Third-order linear plant with the input entering two states."""

    def __init__(self, x0: Sequence[float] = (-1.0, -1.0, -1.0), integrator: str = "euler") -> None:
        if len(x0) != 3:
            raise ValueError(f"x0 must hold 3 values, got {len(x0)}")
        self._integrate = get_integrator(integrator)
        self._x = np.array(x0, dtype=float)

    def describe(self) -> Description:
        # the input is read at the integrator's stage times (u.at), so it may vary over the step
        return Description(inputs=["u"], outputs={"y": 2}, input_order=MAX_INPUT_ORDER)

    def step(self, t: float, dt: float, u: Inputs) -> None:
        def rhs(tau: float, x: np.ndarray) -> np.ndarray:
            v = u.at(tau)["u"]
            return np.array([x[1], -x[0] - 2.0 * x[1] - x[2] + v, x[0] + x[1] - v])

        self._x = self._integrate(rhs, t, self._x, dt)

    def save_state(self) -> bytes:
        return self._x.tobytes()

    def restore_state(self, data: bytes) -> None:
        self._x = np.frombuffer(data, dtype=float).copy()

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [float(self._x[0]), float(self._x[1])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        x1, x2, x3 = self._x.tolist()  # floats: top is called many times per step
        return {"y": -x1 - 2.0 * x2 - x3 + float(u["u"])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"y": {"u": 1.0}}

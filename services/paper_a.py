"""Subsystem A of the seed paper's numerical example (Gu & Asada 2004, Sec. 6.1), as its supplier ships it.

Model (kept private; only y, y' and y'' at trial inputs leave this process)::

    x1' = x2
    x2' = -x1 - x2 - x3 + fct(u)
    x3' =  x1 + x2
    y   = x1                      relative order 2: y'' = -x1 - x2 - x3 + fct(u)

Parameters: ``fct`` in {"tan", "atan", "linear"}, ``x0`` (3 floats), ``integrator`` in
{"euler", "heun", "rk4"}.

Serve it with ``cosim serve services/paper_a.py:SubsystemA --name A``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from cosim_bus import Description, Inputs, Subsystem
from cosim_bus.integrators import get_integrator
from cosim_bus.subsystem import MAX_INPUT_ORDER

# fct and its derivative d fct / du
FUNCTIONS = {
    "tan": (math.tan, lambda u: 1.0 + math.tan(u) ** 2),
    "atan": (math.atan, lambda u: 1.0 / (1.0 + u * u)),
    "linear": (lambda u: u, lambda u: 1.0),
}


class SubsystemA(Subsystem):
    """Third-order linear plant driven through a nonlinear input function fct(u)."""

    def __init__(
        self, fct: str = "tan", x0: Sequence[float] = (1.0, 1.0, 1.0), integrator: str = "euler"
    ) -> None:
        if fct not in FUNCTIONS:
            raise ValueError(f"fct must be one of {', '.join(FUNCTIONS)}, got {fct!r}")
        if len(x0) != 3:
            raise ValueError(f"x0 must hold 3 values, got {len(x0)}")
        self._fct, self._dfct = FUNCTIONS[fct]
        self._integrate = get_integrator(integrator)
        self._x = np.array(x0, dtype=float)

    def describe(self) -> Description:
        # the input is read at the integrator's stage times (u.at), so it may vary over the step
        return Description(inputs=["u"], outputs={"y": 2}, input_order=MAX_INPUT_ORDER)

    def step(self, t: float, dt: float, u: Inputs) -> None:
        fct = self._fct

        def rhs(tau: float, x: np.ndarray) -> np.ndarray:
            return np.array([x[1], -x[0] - x[1] - x[2] + fct(u.at(tau)["u"]), x[0] + x[1]])

        self._x = self._integrate(rhs, t, self._x, dt)

    def save_state(self) -> bytes:
        return self._x.tobytes()

    def restore_state(self, data: bytes) -> None:
        self._x = np.frombuffer(data, dtype=float).copy()

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [float(self._x[0]), float(self._x[1])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        x1, x2, x3 = self._x.tolist()  # floats: top is called many times per step
        return {"y": -x1 - x2 - x3 + self._fct(u["u"])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"y": {"u": float(self._dfct(u["u"]))}}

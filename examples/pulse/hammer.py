"""A supplier's part for the pulse example: a mass on a spring to the wall, pushed by the link force f and,
once, by a hammer blow (a Gaussian pulse of force). Only its position x leaves it.

    m x'' = f - k x + P(t),   P(t) = impulse / (width sqrt(2 pi)) exp(-(t - at)^2 / (2 width^2))

It integrates each step with RK4, reading f at the stages (``u.at``, so f may vary over the step), and keeps
checkpoints (its state and time), so that a step can be redone.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

from cosim_bus import Description, Inputs, Subsystem
from cosim_bus.subsystem import MAX_INPUT_ORDER


class HammeredMass(Subsystem):
    def __init__(self, m: float = 1.0, k: float = 0.0, x0: float = 0.0, v0: float = 0.0, impulse: float = 0.0,
                 at: float = 0.0, width: float = 0.01) -> None:
        if m <= 0 or width <= 0:
            raise ValueError(f"m and width must be > 0, got m = {m}, width = {width}")
        self.m, self.k = float(m), float(k)
        self.impulse, self.at, self.width = float(impulse), float(at), float(width)
        self.t, self.x, self.v = 0.0, float(x0), float(v0)

    def describe(self) -> Description:
        return Description(inputs=["f"], outputs={"x": 2}, input_order=MAX_INPUT_ORDER)

    def pulse(self, t: float) -> float:
        w = self.width
        return self.impulse / (w * math.sqrt(2 * math.pi)) * math.exp(-0.5 * ((t - self.at) / w) ** 2)

    def _accel(self, t: float, x: float, f: float) -> float:
        return (f - self.k * x + self.pulse(t)) / self.m

    def step(self, t: float, dt: float, u: Inputs) -> None:
        x, v = self.x, self.v

        def rhs(tau: float, x: float, v: float) -> tuple[float, float]:
            return v, self._accel(tau, x, u.at(tau)["f"])

        k1 = rhs(t, x, v)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1[0], v + dt / 2 * k1[1])
        k3 = rhs(t + dt / 2, x + dt / 2 * k2[0], v + dt / 2 * k2[1])
        k4 = rhs(t + dt, x + dt * k3[0], v + dt * k3[1])
        self.x = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.t = t + dt

    def derivatives(self) -> dict[str, list[float]]:
        return {"x": [self.x, self.v]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"x": self._accel(self.t, self.x, u["f"])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"x": {"f": 1.0 / self.m}}

    def save_state(self) -> bytes:
        return struct.pack("<3d", self.t, self.x, self.v)

    def restore_state(self, data: bytes) -> None:
        self.t, self.x, self.v = struct.unpack("<3d", data)

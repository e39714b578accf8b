"""Subsystems that misbehave on purpose, for the run-time failure scenarios of ``test_bad_input.py``.

Each is a first-order plant with one input ``u`` and one output ``y`` of relative order 1::

    x' = -a x + b u,   y = x,   y' = -a x + b u   (the "top" value, at trial u)

advanced by explicit Euler, and fails in one way after a given number of completed steps:

* :class:`NaNAfter`      derivatives() returns NaN at the state after step ``after`` (steps count from 0);
* :class:`FlatAfter`     from that state on y' no longer depends on u, so J = ds/dz = 0;
* :class:`Exploding`     the state is multiplied by ``growth`` every step, whatever the input;
* :class:`RaisesOnLargeInput`  step() raises for a large input (a supplier bug the service survives).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from cosim_bus import Description, Subsystem


class _FirstOrder(Subsystem):
    """x' = -a x + b u, y = x (q = 1); counts its completed steps."""

    def __init__(self, x0: float = 1.0, a: float = 1.0, b: float = 1.0) -> None:
        self.x = float(x0)
        self.a = float(a)
        self.b = float(b)
        self.steps = 0

    def gain(self) -> float:
        return self.b

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 1})

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        self.x += dt * (-self.a * self.x + self.gain() * u["u"])
        self.steps += 1

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [self.x]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"y": -self.a * self.x + self.gain() * u["u"]}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"y": {"u": self.gain()}}


class NaNAfter(_FirstOrder):
    """Returns y = NaN from derivatives() once ``after`` steps are done (so step ``after`` fails)."""

    def __init__(self, x0: float = 1.0, after: int = 5) -> None:
        super().__init__(x0)
        self.after = int(after)

    def derivatives(self) -> dict[str, list[float]]:
        return {"y": [math.nan if self.steps > self.after else self.x]}


class FlatAfter(_FirstOrder):
    """y' = -a x + b u until ``after`` steps are done, then y' = -a x: the top no longer sees u.

    So the Jacobian at the state after step ``after`` is zero and step ``after`` fails.
    """

    def __init__(self, x0: float = 1.0, after: int = 3) -> None:
        super().__init__(x0)
        self.after = int(after)

    def gain(self) -> float:
        return 0.0 if self.steps > self.after else self.b


class Exploding(_FirstOrder):
    """x_{k+1} = growth * x_k whatever u is: y grows geometrically and drags s past its bound."""

    def __init__(self, x0: float = 1.0, growth: float = 10.0) -> None:
        super().__init__(x0)
        self.growth = float(growth)

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        self.x *= self.growth
        self.steps += 1


class RaisesOnLargeInput(_FirstOrder):
    """Raises RuntimeError from step() when |u| > limit (a supplier bug the service must survive)."""

    def __init__(self, x0: float = 1.0, limit: float = 100.0) -> None:
        super().__init__(x0)
        self.limit = float(limit)

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        if abs(u["u"]) > self.limit:
            raise RuntimeError(f"input {u['u']} is out of the model's range")
        super().step(t, dt, u)

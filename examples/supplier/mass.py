"""A supplier's part: a mass on a spring to the wall, pushed by a force f. Only its position x leaves it."""

from collections.abc import Mapping

from cosim_bus import Description, Inputs, Subsystem


class Mass(Subsystem):
    # rule 1: the system file's parameters, as keywords with defaults; a bad value is a ValueError
    def __init__(self, m: float = 1.0, k: float = 0.0, x0: float = 0.0, v0: float = 0.0) -> None:
        if m <= 0:
            raise ValueError(f"m must be > 0, got {m}")
        self.m, self.k = float(m), float(k)
        self.x, self.v = float(x0), float(v0)  # the private state

    # rule 2: the ports; x'' is the first derivative of x that depends on f, so x has relative order 2
    def describe(self) -> Description:
        return Description(inputs=["f"], outputs={"x": 2})

    # rule 3: from t to t + dt, here by semi-implicit Euler with f held over the step
    def step(self, t: float, dt: float, u: Inputs) -> None:
        self.v += dt * (u["f"] - self.k * self.x) / self.m
        self.x += dt * self.v

    # rule 4: x and x' at the current state (they do not depend on f)
    def derivatives(self) -> dict[str, list[float]]:
        return {"x": [self.x, self.v]}

    # rule 5: x'' at a trial force u, the state left as it is
    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"x": (u["f"] - self.k * self.x) / self.m}

    # rule 6, optional: d x'' / d f (without it the coordinator takes differences of top)
    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"x": {"f": 1.0 / self.m}}

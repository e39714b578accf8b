"""Bodies that hold one another, as their suppliers would ship them (models kept private).

Vertical motion, positions x measured downward from where each element's connection point starts
(springs unstretched at x = 0), gravity g downward; SI units (kg, N/m, N s/m, m, s).

``SpringChain``: n masses hanging from a fixed support by spring-damper pairs; the last mass is the
chain's end, where the force F of whatever it holds acts (input F, downward positive)::

    m_i x_i'' = m_i g - f_i + f_(i+1)   (+ F on the end mass, i = n)
    f_i = k_i d_i (1 + (d_i / d0_i)^2) + c_i d_i',   d_i = x_i - x_(i-1),  x_0 = 0 (the support)

(d0_i = 0 means a linear spring). Outputs of the end mass: ``x`` (relative order 2: x'' depends on F)
and ``v`` (relative order 1).

``Load``: a rigid body of mass M under gravity, driven by F_ext(t) = F0 sin(w t) and held through the
force F (input)::

    M x'' = M g + F0 sin(w t) + F;          outputs x (order 2) and v (order 1)

Common parameters: ``integrator`` (euler, heun, rk4) and ``substeps`` per macro step. Both read F at the
integrator's stage times (so it may vary over the step: polynomial inputs) and save and restore their state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from cosim_bus import Description, Input, Inputs, Output, Subsystem
from cosim_bus.integrators import get_integrator, substeps
from cosim_bus.subsystem import MAX_INPUT_ORDER

G = 9.81


class _Body(Subsystem):
    """Shared parts: state (positions, velocities), stepping, the two end outputs."""

    def __init__(self, integrator: str, substeps: int, n: int) -> None:
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps!r}")
        self._integrate = get_integrator(integrator)
        self._substeps = int(substeps)
        self._n = n
        self._x = np.zeros(2 * n)  # positions, then velocities
        self._t = 0.0
        self._a0: float | None = None  # end acceleration at F = 0 for the current state (top is affine in F)

    def describe(self) -> Description:
        return Description(inputs=[Input("F", "N")], outputs=[Output("x", 2, "m"), Output("v", 1, "m/s")],
                           input_order=MAX_INPUT_ORDER)

    def _accel(self, t: float, x: np.ndarray, F: float) -> np.ndarray:
        raise NotImplementedError

    def step(self, t: float, dt: float, u: Inputs) -> None:
        n = self._n
        inputs = u if isinstance(u, Inputs) else Inputs(u, t)  # a plain mapping: held

        def rhs(tt: float, x: np.ndarray) -> np.ndarray:
            return np.concatenate([x[n:], self._accel(tt, x, float(inputs.at(tt)["F"]))])

        self._x = substeps(self._integrate, rhs, t, self._x, dt, self._substeps)
        self._t = t + dt
        self._a0 = None

    def save_state(self) -> bytes:
        return np.array([self._t, *self._x.tolist()]).tobytes()

    def restore_state(self, data: bytes) -> None:
        saved = np.frombuffer(data, dtype=float)
        if saved.size != 2 * self._n + 1:
            raise ValueError(f"a saved state of this body holds {2 * self._n + 1} numbers, got {saved.size}")
        self._t = float(saved[0])
        self._x = saved[1:].copy()
        self._a0 = None  # recomputed by top() for the restored state

    def derivatives(self) -> dict[str, list[float]]:
        n = self._n
        return {"x": [float(self._x[n - 1]), float(self._x[2 * n - 1])], "v": [float(self._x[2 * n - 1])]}

    def _end_mass(self) -> float:
        raise NotImplementedError

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        if self._a0 is None:
            self._a0 = float(self._accel(self._t, self._x, 0.0)[-1])
        a = self._a0 + float(u["F"]) / self._end_mass()
        return {"x": a, "v": a}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"x": {"F": 1.0 / self._end_mass()}, "v": {"F": 1.0 / self._end_mass()}}


class SpringChain(_Body):
    """Masses in series hanging from a support; the end mass is held at its output port."""

    def __init__(self, m: Sequence[float] = (1.0, 0.5), k: Sequence[float] = (400.0, 300.0),
                 c: Sequence[float] = (2.0, 1.5), d0: Sequence[float] | None = None, g: float = G,
                 integrator: str = "rk4", substeps: int = 4) -> None:
        n = len(m)
        if n < 1 or len(k) != n or len(c) != n or (d0 is not None and len(d0) != n):
            raise ValueError(f"m, k, c (and d0) must hold one value per mass, got {len(m)}, {len(k)}, {len(c)}")
        if any(not (v > 0 and math.isfinite(v)) for v in (*m, *k)) or any(v < 0 for v in c):
            raise ValueError("masses and stiffnesses must be positive, dampings >= 0")
        super().__init__(integrator, substeps, n)
        self._m, self._k, self._c = ([float(v) for v in vals] for vals in (m, k, c))
        self._d0 = [0.0] * n if d0 is None else [float(v) for v in d0]
        self._g = float(g)

    def _end_mass(self) -> float:
        return self._m[-1]

    def _accel(self, t: float, x: np.ndarray, F: float) -> np.ndarray:
        n = self._n
        pos, vel = x[:n].tolist(), x[n:].tolist()
        f = []  # tension of spring i: pulls mass i up and mass i - 1 down
        for i in range(n):
            d = pos[i] - (pos[i - 1] if i else 0.0)
            dd = vel[i] - (vel[i - 1] if i else 0.0)
            hard = 1.0 + (d / self._d0[i]) ** 2 if self._d0[i] > 0 else 1.0
            f.append(self._k[i] * d * hard + self._c[i] * dd)
        a = [(self._m[i] * self._g - f[i] + (f[i + 1] if i + 1 < n else F)) / self._m[i] for i in range(n)]
        return np.array(a)


class Load(_Body):
    """A rigid body under gravity and a sinusoidal external force, held through the force F."""

    def __init__(self, M: float = 2.0, F0: float = 10.0, w: float = 6.0, g: float = G,
                 integrator: str = "rk4", substeps: int = 1) -> None:
        if not (M > 0 and math.isfinite(M)):
            raise ValueError(f"M must be positive, got {M!r}")
        super().__init__(integrator, substeps, 1)
        self._M, self._F0, self._w, self._g = float(M), float(F0), float(w), float(g)

    def _end_mass(self) -> float:
        return self._M

    def _accel(self, t: float, x: np.ndarray, F: float) -> np.ndarray:
        return np.array([self._g + (self._F0 * math.sin(self._w * t) + F) / self._M])

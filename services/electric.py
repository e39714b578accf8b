"""Circuit branches that meet at one node, as three suppliers would ship them (models kept private).

Each branch is a two-terminal element between the node and ground. Currents are counted into the
branch (from the node), voltages are node-to-ground; SI units (V, A, H, F, ohm, s).

``InductiveBranch`` decides its current (input: the node voltage v, output: i)::

    L i' = v - R i - E - v_d                    i' depends on v: relative order 1
    C_d v_d' = i - I_D(v_d)                     only with diode = true: a diode-like conductance
                                                I_D(v) = I_s (exp(v / V_T) - 1) in parallel with C_d

``CapacitiveBranch`` decides its voltage (input: the current i into it, output: v)::

    C v_c' = i - G_leak v_c - I_D(v_c)         I_D only with diode = true
    v = v_c + R_s i                             R_s = 0: v = v_c, relative order 1;
                                                R_s > 0: v depends on i directly, relative order 0

``CurrentSource`` delivers i_s(t) = I0 + I1 sin(w t + phi) into the node and takes no input. A source has
no relative order; it declares ``order`` (default 2) and exposes i_s, ..., i_s^(order) exactly.
``VoltageSource`` is the ideal voltage source e(t) = V0 + V1 sin(w t + phi), output ``v``, the same way.

Common parameters: ``integrator`` (euler, heun, rk4) and ``substeps`` (integrator steps per macro step).
The branches read their input at the integrator's stage times, so it may vary over the step (polynomial
inputs); all classes save and restore their whole state.
Serve one with ``cosim serve services/electric.py:InductiveBranch --name L1``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from cosim_bus import Description, Input, Inputs, Output, Subsystem
from cosim_bus.integrators import Stepped
from cosim_bus.subsystem import MAX_INPUT_ORDER

# exp() argument above which the diode law continues linearly (keeps a wild trial input finite)
_EXP_MAX = 40.0


def diode_current(v: float, i_s: float, v_t: float) -> float:
    """I_s (exp(v / V_T) - 1), continued linearly beyond v / V_T = 40."""
    x = v / v_t
    if x <= _EXP_MAX:
        return i_s * math.expm1(x)
    return i_s * (math.exp(_EXP_MAX) * (1.0 + x - _EXP_MAX) - 1.0)


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


class InductiveBranch(Stepped):
    """Series R-L(-E) branch, optionally ending in a diode-like conductance parallel to C_d."""

    def __init__(self, L: float = 0.5, R: float = 1.0, E: float = 0.0, diode: bool = False, C_d: float = 0.5,
                 I_s: float = 0.01, V_T: float = 0.25, i0: float = 0.0, vd0: float = 0.0,
                 integrator: str = "rk4", substeps: int = 4) -> None:
        super().__init__(integrator, substeps)
        _check_positive(L=L, C_d=C_d, I_s=I_s, V_T=V_T)
        self._L, self._R, self._E, self._diode = float(L), float(R), float(E), bool(diode)
        self._Cd, self._Is, self._VT = float(C_d), float(I_s), float(V_T)
        self._x = np.array([i0, vd0 if diode else 0.0], dtype=float)

    def describe(self) -> Description:
        return Description(inputs=[Input("v", "V")], outputs=[Output("i", 1, "A")], input_order=MAX_INPUT_ORDER)

    def _rhs(self, x: np.ndarray, v: float) -> np.ndarray:
        i, vd = x
        if not self._diode:
            return np.array([(v - self._R * i - self._E) / self._L, 0.0])
        return np.array([(v - self._R * i - self._E - vd) / self._L,
                         (i - diode_current(vd, self._Is, self._VT)) / self._Cd])

    def step(self, t: float, dt: float, u: Inputs) -> None:
        self._advance(t, dt, u, "v")

    def derivatives(self) -> dict[str, list[float]]:
        return {"i": [float(self._x[0])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {"i": float(self._rhs(self._x, float(u["v"]))[0])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"i": {"v": 1.0 / self._L}}


class CapacitiveBranch(Stepped):
    """Capacitor with an optional leak resistor, diode-like conductance and series resistance."""

    def __init__(self, C: float = 1.0, G_leak: float = 0.0, R_s: float = 0.0, diode: bool = False,
                 I_s: float = 0.01, V_T: float = 0.25, v0: float = 0.0, integrator: str = "rk4",
                 substeps: int = 4) -> None:
        super().__init__(integrator, substeps)
        _check_positive(C=C, I_s=I_s, V_T=V_T)
        for name, value in (("G_leak", G_leak), ("R_s", R_s)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be >= 0 and finite, got {value!r}")
        self._C, self._G, self._Rs, self._diode = float(C), float(G_leak), float(R_s), bool(diode)
        self._Is, self._VT = float(I_s), float(V_T)
        self._x = np.array([v0], dtype=float)

    def describe(self) -> Description:
        return Description(inputs=[Input("i", "A")], outputs=[Output("v", 0 if self._Rs > 0 else 1, "V")],
                           input_order=MAX_INPUT_ORDER)

    def _rhs(self, x: np.ndarray, i: float) -> np.ndarray:
        vc = x[0]
        leak = self._G * vc + (diode_current(vc, self._Is, self._VT) if self._diode else 0.0)
        return np.array([(i - leak) / self._C])

    def step(self, t: float, dt: float, u: Inputs) -> None:
        self._advance(t, dt, u, "i")

    def derivatives(self) -> dict[str, list[float]]:
        return {"v": [] if self._Rs > 0 else [float(self._x[0])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        i = float(u["i"])
        if self._Rs > 0:
            return {"v": float(self._x[0] + self._Rs * i)}
        return {"v": float(self._rhs(self._x, i)[0])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"v": {"i": self._Rs if self._Rs > 0 else 1.0 / self._C}}


class _Sine(Subsystem):
    """y(t) = A0 + A1 sin(w t + phi), exact; exposes derivatives up to ``order``; no input."""

    PORT, UNIT = "y", ""

    def __init__(self, A0: float, A1: float, w: float, phi: float, order: int) -> None:
        if not isinstance(order, int) or not 0 <= order <= 8:
            raise ValueError(f"order must be an int in 0..8, got {order!r}")
        self._A0, self._A1, self._w, self._phi, self._order = float(A0), float(A1), float(w), float(phi), order
        self._t = 0.0

    def value(self, t: float, k: int = 0) -> float:
        """d^k y / dt^k at t."""
        s = self._A1 * self._w**k * math.sin(self._w * t + self._phi + k * math.pi / 2)
        return s + (self._A0 if k == 0 else 0.0)

    def describe(self) -> Description:
        return Description(inputs=[], outputs=[Output(self.PORT, self._order, self.UNIT)])

    def step(self, t: float, dt: float, u: Inputs) -> None:
        self._t = t + dt

    def save_state(self) -> bytes:
        return np.array([self._t]).tobytes()

    def restore_state(self, data: bytes) -> None:
        self._t = float(np.frombuffer(data, dtype=float)[0])

    def derivatives(self) -> dict[str, list[float]]:
        return {self.PORT: [self.value(self._t, k) for k in range(self._order)]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        return {self.PORT: self.value(self._t, self._order)}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {self.PORT: {}}


class CurrentSource(_Sine):
    """i_s(t) = I0 + I1 sin(w t + phi) into the node."""

    PORT, UNIT = "i", "A"

    def __init__(self, I0: float = 1.0, I1: float = 0.5, w: float = 2.0, phi: float = 0.0, order: int = 2) -> None:
        super().__init__(I0, I1, w, phi, order)


class VoltageSource(_Sine):
    """e(t) = V0 + V1 sin(w t + phi) at the node (an ideal source: it takes no current input)."""

    PORT, UNIT = "v", "V"

    def __init__(self, V0: float = 1.0, V1: float = 0.0, w: float = 2.0, phi: float = 0.0, order: int = 2) -> None:
        super().__init__(V0, V1, w, phi, order)

"""The evaporator branch of a refrigeration cycle (Gu & Asada 2004, Fig. 2), lumped, as suppliers ship it.

Units: pressure in bar, mass flow in g/s, mass in g, temperature in degrees C (kelvin inside the
saturation law), heat in W, time in s. Refrigerant properties are R134a-like constants (see the
example's README for where they come from and what they leave out).

``Evaporator``: an expansion orifice fed from the condenser at the fixed pressure p_cond, a two-phase
refrigerant volume and the tube wall exchanging heat with room air. State: p (vapour pressure), M_l
(liquid inventory), T_w (wall temperature). Input: ``mdot`` (vapour mass flow leaving the outlet).
Output: ``p`` (outlet pressure), relative order 1::

    mdot_in  = K_v sqrt(p_cond - p)                           orifice (liquid, incompressible)
    mdot_ev  = UA_r (1 - exp(-M_l / M_s)) (T_w - T_sat(p)) / h_fg    wetted wall boils the liquid
    dM_l/dt  = mdot_in - mdot_ev
    dp/dt    = (R T_v / V_v) (mdot_ev - mdot)                 vapour space: ideal gas at fixed T_v
    C_w dT_w/dt = UA_a (T_air - T_w) - h_fg mdot_ev
    T_sat(p) = 1 / (1 / T0 - (R / h_fg) ln(p / p0))           Clausius-Clapeyron through (p0, T0)

``SuctionLine``: the pipe from the evaporators' merging point to the accumulator, and the accumulator
drained by the compressor. State: mdot (pipe flow), p_acc. Input: ``p`` (pressure at the merging point).
Output: ``mdot`` (flow into the pipe), relative order 1::

    dmdot/dt  = (p - p_acc - K_f mdot |mdot|) / I             lumped inertance I = L / A (``inertance``),
                                                              quadratic friction
    dp_acc/dt = (R T_v / V_a) (mdot - mdot_c)
    mdot_c    = eta V_disp p_acc / (R T_v)                    compressor: fixed displacement, suction density

Both use their supplier's integrator (``integrator``, ``substeps`` per macro step), read their input at
its stage times (so it may vary over the step: polynomial inputs) and save and restore their state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from cosim_bus import Description, Input, Inputs, Output
from cosim_bus.integrators import Stepped
from cosim_bus.subsystem import MAX_INPUT_ORDER

R_GAS = 81.49e-3   # J/(g K): specific gas constant of R134a, 8.314 / 102.03
H_FG = 198.0       # J/g: latent heat of vaporisation near -10 C
P0, T0 = 2.928, 273.15   # bar, K: a saturation point of R134a (0 C)
KELVIN = 273.15
BAR = 1e5          # Pa


def t_sat(p: float) -> float:
    """Saturation temperature in degrees C at pressure p in bar (Clausius-Clapeyron)."""
    return 1.0 / (1.0 / T0 - (R_GAS / H_FG) * math.log(max(p, 1e-6) / P0)) - KELVIN


def _positive(**values: float) -> None:
    for name, value in values.items():
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")


class Evaporator(Stepped):
    """Orifice + two-phase volume + wall; outlet pressure out, outlet vapour flow in."""

    def __init__(self, p_cond: float = 10.0, K_v: float = 5.0, V_v: float = 0.002, T_v: float = 268.0,
                 UA_r: float = 400.0, M_s: float = 100.0, UA_a: float = 300.0, C_w: float = 4000.0,
                 T_air: float = 25.0, p0: float = 3.5, M0: float = 50.0, Tw0: float | None = None,
                 integrator: str = "rk4", substeps: int = 2) -> None:
        super().__init__(integrator, substeps)
        _positive(p_cond=p_cond, K_v=K_v, V_v=V_v, T_v=T_v, UA_r=UA_r, M_s=M_s, UA_a=UA_a, C_w=C_w, p0=p0)
        if not p0 < p_cond:
            raise ValueError(f"the initial pressure p0 = {p0} must lie below p_cond = {p_cond}")
        self._pc, self._Kv, self._UAr, self._Ms = float(p_cond), float(K_v), float(UA_r), float(M_s)
        self._UAa, self._Cw, self._Tair = float(UA_a), float(C_w), float(T_air)
        self._c = R_GAS * T_v / V_v / BAR  # bar per gram of vapour
        self._x = np.array([p0, M0, T_air if Tw0 is None else Tw0], dtype=float)
        self._dp0: float | None = None  # dp/dt at mdot = 0 for the current state

    def describe(self) -> Description:
        return Description(inputs=[Input("mdot", "g/s")], outputs=[Output("p", 1, "bar")], input_order=MAX_INPUT_ORDER)

    def flows(self, x: np.ndarray) -> tuple[float, float]:
        """(mdot_in, mdot_ev) in g/s at state x."""
        p, M, Tw = x
        m_in = self._Kv * math.sqrt(max(self._pc - p, 0.0))
        m_ev = self._UAr * -math.expm1(-max(M, 0.0) / self._Ms) * (Tw - t_sat(p)) / H_FG
        return m_in, m_ev

    def _rhs(self, x: np.ndarray, mdot: float) -> np.ndarray:
        m_in, m_ev = self.flows(x)
        return np.array([self._c * (m_ev - mdot), m_in - m_ev,
                         (self._UAa * (self._Tair - x[2]) - H_FG * m_ev) / self._Cw])

    def step(self, t: float, dt: float, u: Inputs) -> None:
        self._advance(t, dt, u, "mdot")
        self._dp0 = None

    def restore_state(self, data: bytes) -> None:
        super().restore_state(data)
        self._dp0 = None  # recomputed by top() for the restored state

    def derivatives(self) -> dict[str, list[float]]:
        return {"p": [float(self._x[0])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        if self._dp0 is None:
            self._dp0 = self._c * self.flows(self._x)[1]
        return {"p": self._dp0 - self._c * float(u["mdot"])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"p": {"mdot": -self._c}}


class SuctionLine(Stepped):
    """Pipe inertance with quadratic friction into an accumulator drained by the compressor."""

    def __init__(self, inertance: float = 1e5, K_f: float = 1.28e-4, V_a: float = 0.01, T_v: float = 268.0,
                 V_disp: float = 0.003, eta: float = 1.0, m0: float = 0.0, p_acc0: float = 3.5,
                 integrator: str = "rk4", substeps: int = 2) -> None:
        super().__init__(integrator, substeps)
        _positive(inertance=inertance, K_f=K_f, V_a=V_a, T_v=T_v, V_disp=V_disp, eta=eta, p_acc0=p_acc0)
        self._gain = 1e8 / float(inertance)  # (g/s^2) per bar: 1e5 Pa/bar * 1e3 g/kg / (L / A)
        self._Kf = float(K_f)
        self._ca = R_GAS * T_v / V_a / BAR  # bar per gram
        self._drain = eta * V_disp * BAR / (R_GAS * T_v)  # g/s per bar of p_acc
        self._x = np.array([m0, p_acc0], dtype=float)
        self._dm0: float | None = None

    def describe(self) -> Description:
        return Description(inputs=[Input("p", "bar")], outputs=[Output("mdot", 1, "g/s")], input_order=MAX_INPUT_ORDER)

    def _rhs(self, x: np.ndarray, p: float) -> np.ndarray:
        m, pa = x
        return np.array([self._gain * (p - pa - self._Kf * m * abs(m)), self._ca * (m - self._drain * pa)])

    def step(self, t: float, dt: float, u: Inputs) -> None:
        self._advance(t, dt, u, "p")
        self._dm0 = None

    def restore_state(self, data: bytes) -> None:
        super().restore_state(data)
        self._dm0 = None  # recomputed by top() for the restored state

    def derivatives(self) -> dict[str, list[float]]:
        return {"mdot": [float(self._x[0])]}

    def top(self, u: Mapping[str, float]) -> dict[str, float]:
        if self._dm0 is None:
            self._dm0 = float(self._rhs(self._x, 0.0)[0])
        return {"mdot": self._dm0 + self._gain * float(u["p"])}

    def top_jacobian(self, u: Mapping[str, float]) -> dict[str, dict[str, float]]:
        return {"mdot": {"p": self._gain}}

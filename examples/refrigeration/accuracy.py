"""The refrigeration branch against a monolithic full-knowledge solution, in both forms of the junction.

Run ``python examples/refrigeration/accuracy.py``: it prints the table of
examples/refrigeration/README.md and writes ``accuracy.json`` next to this file.

The reference knows both evaporators' and the suction line's equations (restated here from
``services/refrigeration.py``) and the parameters of ``branch.toml``, and reduces the index by hand. With
one pressure p at the merge, differentiating p_A = p_B once gives c_A (mdot_ev,A - mdot_A) =
c_B (mdot_ev,B - mdot_B); with mdot_A + mdot_B = mdot_line the outlet flows follow from the state:

    mdot_A = (c_B mdot_line + c_A mdot_ev,A - c_B mdot_ev,B) / (c_A + c_B),   mdot_B = mdot_line - mdot_A

and the state (p, M_A, Tw_A, M_B, Tw_B, mdot_line, p_acc) is integrated with
``solve_ivp(method="Radau", rtol=1e-10, atol=1e-12)``. The same formula at t = 0 gives the consistent
initial outlet flows of the system files (a test checks them).

The coupling table compares the coupling forms (``coordinator.coupling``: hold, extrapolate, iterate) with
heun and rk4 in the evaporators and the line (substeps as the files have them, 2), over the first 20 s: the
max error of A.p against the Radau reference and against the same integrator applied monolithically to
the index-reduced reference with the same dt and substeps (what the suppliers' integrator could give
without the coupling), the observed order between consecutive dts, and the passes per step; the vector form
with both integrators, the reduced form with rk4. ``python examples/refrigeration/accuracy.py --coupling``
prints only that table.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent


sys.path.insert(0, str(HERE.parent))
import compare  # noqa: E402  (examples/compare.py: what the accuracy scripts share)

VECTOR, REDUCED = HERE / "branch.toml", HERE / "branch_reduced.toml"
JSON_PATH = HERE / "accuracy.json"
DTS = (0.1, 0.01)
KEYS = {"vector": ("A.p", "line.mdot", "z.merge_A", "z.merge_B"), "reduced": ("A.p", "line.mdot", "z.merge_A")}

# R134a-like constants, as in services/refrigeration.py
R_GAS, H_FG, P0, T0, KELVIN, BAR = 81.49e-3, 198.0, 2.928, 273.15, 273.15, 1e5


def t_sat(p: float) -> float:
    return 1.0 / (1.0 / T0 - (R_GAS / H_FG) * math.log(p / P0)) - KELVIN


class Reference:
    """State: p, then (M_l, T_w) of each evaporator, then mdot and p_acc of the line."""

    def __init__(self, path: Path = VECTOR) -> None:
        params = compare.system_parameters(path)
        self.names = [n for n, p in params.items() if p["class"] == "Evaporator"]
        assert len(self.names) == 2
        self.ev = [params[n] for n in self.names]
        self.line = next(p for p in params.values() if p["class"] == "SuctionLine")
        self.c = [R_GAS * p["T_v"] / p["V_v"] / BAR for p in self.ev]

    def evaporation(self, e: dict[str, Any], p: float, M: float, Tw: float) -> tuple[float, float]:
        m_in = e["K_v"] * math.sqrt(max(e["p_cond"] - p, 0.0))
        m_ev = e["UA_r"] * -math.expm1(-max(M, 0.0) / e["M_s"]) * (Tw - t_sat(p)) / H_FG
        return m_in, m_ev

    def outlets(self, x: np.ndarray) -> tuple[float, float, list[tuple[float, float]]]:
        p, m_line = x[0], x[5]
        fl = [self.evaporation(e, p, x[1 + 2 * k], x[2 + 2 * k]) for k, e in enumerate(self.ev)]
        cA, cB = self.c
        mA = (cB * m_line + cA * fl[0][1] - cB * fl[1][1]) / (cA + cB)
        return mA, m_line - mA, fl

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        mA, _, fl = self.outlets(x)
        p, m_line, p_acc = x[0], x[5], x[6]
        dx = np.zeros(7)
        dx[0] = self.c[0] * (fl[0][1] - mA)
        for k, e in enumerate(self.ev):
            m_in, m_ev = fl[k]
            dx[1 + 2 * k] = m_in - m_ev
            dx[2 + 2 * k] = (e["UA_a"] * (e["T_air"] - x[2 + 2 * k]) - H_FG * m_ev) / e["C_w"]
        L = self.line
        c_a = R_GAS * L["T_v"] / L["V_a"] / BAR
        drain = L["eta"] * L["V_disp"] * BAR / (R_GAS * L["T_v"])
        dx[5] = 1e8 / L["inertance"] * (p - p_acc - L["K_f"] * m_line * abs(m_line))
        dx[6] = c_a * (m_line - drain * p_acc)
        return dx

    def x0(self) -> np.ndarray:
        pa, pb = (e["p0"] for e in self.ev)
        assert pa == pb, "both evaporators must start at one pressure"
        x = [pa]
        for e in self.ev:
            x += [e["M0"], e["T_air"] if e["Tw0"] is None else e["Tw0"]]
        return np.array([*x, self.line["m0"], self.line["p_acc0"]], dtype=float)

    def initial_z(self) -> tuple[float, float]:
        m_a, m_b, _ = self.outlets(self.x0())
        return m_a, m_b

    def solve(self, t_end: float) -> Any:
        return compare.radau(self.rhs, t_end, self.x0())

    def columns(self, sol: Any):
        def at(t: np.ndarray) -> dict[str, np.ndarray]:
            X = sol.sol(t)
            out = {f"{n}.p": X[0] for n in self.names}
            out["line.mdot"] = X[5]
            flows = np.array([self.outlets(X[:, k])[:2] for k in range(len(t))])
            out.update({f"z.merge_{n}": flows[:, k] for k, n in enumerate(self.names)})
            return out
        return at


def accuracy_table(forms: Sequence[str] = ("vector", "reduced"), dts: Sequence[float] = DTS,
                   t_end: float | None = None, work_dir: Path | None = None) -> dict[str, Any]:
    """Co-simulate each form at each dt (memory transport, window z-query) and compare with the reference."""
    from cosim_bus.config import load_system

    t_end = t_end or load_system(VECTOR).config.run.t_end
    ref = Reference()
    sol = ref.solve(t_end)
    at = ref.columns(sol)
    end = at(np.array([t_end]))
    rows: list[dict[str, Any]] = []
    for form in forms:
        path = VECTOR if form == "vector" else REDUCED
        for dt in dts:
            summary, cols = compare.run(path, [f"run.dt={dt}", f"run.t_end={t_end}"], work_dir)
            rows.append({"form": form, "dt": dt, "status": summary.status, "steps": summary.steps,
                         "converged": summary.converged, "index": summary.index,
                         "round_trips_per_step": summary.round_trips_per_step,
                         **compare.errors(cols, at, KEYS[form])})
    for form in forms:
        compare.add_orders([r for r in rows if r["form"] == form], KEYS[form])
    return {"setup": {"reference": "solve_ivp Radau, rtol 1e-10, atol 1e-12, index reduced by hand",
                      "zquery": "window", "transport": "memory", "t_end": t_end},
            "reference": {"status": sol.status, "nfev": int(sol.nfev), "z0": list(ref.initial_z()),
                          "end": {k: float(v[0]) for k, v in end.items()},
                          "t_sat_end": t_sat(float(end["A.p"][0]))},
            "rows": rows}


def markdown(table: dict[str, Any]) -> str:
    out = []
    for form in ("vector", "reduced"):
        sel = [r for r in table["rows"] if r["form"] == form]
        if sel:
            name = "branch.toml" if form == "vector" else "branch_reduced.toml"
            trips = ", ".join(f"{r['round_trips_per_step']:.2f}" for r in sel)
            out.append(f"**{form} form** (`{name}`, {compare.constraints_text(sel[0]['index'])}; round trips per "
                       f"step {trips})"
                       "\n\n" + compare.error_table(sel, KEYS[form], ("A.p", "line.mdot")))
    return "\n\n".join(out)


# -- coupling forms ----------------------------------------------------------------------------------------
#: (integrator, coupling form, coupling order) of the coupling table
COUPLING_FORMS = compare.COUPLING_FORMS
#: the reduced form gives the vector form's numbers (tests check it for hold and rk4 + iterate 2): rk4 only
REDUCED_FORMS = tuple(f for f in COUPLING_FORMS if f[0] == "rk4")
COUPLING_DTS = (0.1, 0.05, 0.025)
COUPLING_T_END = 20.0
COUPLING_KEY = "A.p"


def coupling_table(form: str = "vector", dts: Sequence[float] = COUPLING_DTS,
                   forms: Sequence[tuple[str, str, int]] | None = None, t_end: float = COUPLING_T_END,
                   work_dir: Path | None = None) -> dict[str, Any]:
    """Max |A.p - reference| per coupling form, integrator and dt, beside the same integrator applied
    monolithically to the index-reduced reference (same dt and substeps); observed orders between
    consecutive dts; passes per step. Every subsystem's integrator is overridden, its substeps kept."""
    path = VECTOR if form == "vector" else REDUCED
    forms = forms if forms is not None else (COUPLING_FORMS if form == "vector" else REDUCED_FORMS)
    ref = Reference(path)
    return compare.coupling_table(path, ref, ref.x0(), COUPLING_KEY, forms, dts, t_end, work_dir=work_dir)


def coupling_tables(forms: Sequence[str] = ("vector", "reduced"), **kw: Any) -> dict[str, Any]:
    return {form: coupling_table(form, **kw) for form in forms}


def coupling_text(tables: dict[str, Any]) -> str:
    return "\n\n".join(f"**{form} form** (`{t['setup']['system']}`, first {t['setup']['t_end']:g} s, max err of "
                       f"{t['setup']['key']}; in brackets: times the monolithic error)\n\n"
                       + compare.coupling_markdown(t) for form, t in tables.items())


def notes(table: dict[str, Any]) -> str:
    """The consistent start and the end of the reference, then the coupling tables."""
    r = table["reference"]
    e = r["end"]
    return ("\nconsistent outlet flows at t = 0: " + ", ".join(f"{v:.15g}" for v in r["z0"]) + " g/s\n"
            f"reference at t = {table['setup']['t_end']:g} s: p = {e['A.p']:.4g} bar (T_sat = {r['t_sat_end']:.2f} C), "
            f"mdot_A = {e['z.merge_A']:.4g} g/s, mdot_B = {e['z.merge_B']:.4g} g/s, "
            f"mdot_line = {e['line.mdot']:.4g} g/s\n\nCoupling forms:\n\n" + coupling_text(table["coupling"]))


def main(argv: Sequence[str] | None = None) -> int:
    return compare.main(argv, JSON_PATH, coupling_tables, accuracy_table, markdown, notes, coupling_text)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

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

import json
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
            out.append(f"**{form} form** (`{name}`, constraints {sel[0]['index']}; round trips per step {trips})"
                       "\n\n" + compare.error_table(sel, KEYS[form], ("A.p", "line.mdot")))
    return "\n\n".join(out)


# -- coupling forms ----------------------------------------------------------------------------------------
#: (integrator, coupling form, coupling order) of the coupling table
COUPLING_FORMS: tuple[tuple[str, str, int], ...] = (
    ("heun", "hold", 0), ("heun", "extrapolate", 1), ("heun", "iterate", 1), ("heun", "iterate", 2),
    ("rk4", "hold", 0), ("rk4", "extrapolate", 1), ("rk4", "iterate", 1), ("rk4", "iterate", 2),
)
#: the reduced form gives the vector form's numbers (tests check it for hold and rk4 + iterate 2): rk4 only
REDUCED_FORMS = tuple(f for f in COUPLING_FORMS if f[0] == "rk4")
COUPLING_DTS = (0.1, 0.05, 0.025)
COUPLING_T_END = 20.0
COUPLING_KEY = "A.p"


class FixedStep:
    """``method`` of cosim_bus.integrators on the index-reduced x' = f(t, x) (full knowledge), with the macro
    step dt and ``substeps`` steps per macro step, as the suppliers take them; ``sol(t)`` gives the states on
    its grid, so :meth:`Reference.columns` reads it as it reads the Radau solution."""

    def __init__(self, rhs, x0: np.ndarray, method: str, dt: float, t_end: float, substeps: int) -> None:
        from cosim_bus import integrators

        step = integrators.get_integrator(method)
        x, X = np.asarray(x0, dtype=float), [np.asarray(x0, dtype=float)]
        for k in range(round(t_end / dt)):
            x = integrators.substeps(step, rhs, k * dt, x, dt, substeps)
            X.append(x)
        self.dt, self.X = dt, np.array(X).T

    def sol(self, t: np.ndarray) -> np.ndarray:
        return self.X[:, np.rint(np.asarray(t) / self.dt).astype(int)]


def coupling_table(form: str = "vector", dts: Sequence[float] = COUPLING_DTS,
                   forms: Sequence[tuple[str, str, int]] | None = None, t_end: float = COUPLING_T_END,
                   work_dir: Path | None = None) -> dict[str, Any]:
    """Max |A.p - reference| per coupling form, integrator and dt, beside the same integrator applied
    monolithically to the index-reduced reference (same dt and substeps); observed orders between
    consecutive dts; passes per step. Every subsystem's integrator is overridden, its substeps kept."""
    path = VECTOR if form == "vector" else REDUCED
    forms = forms if forms is not None else (COUPLING_FORMS if form == "vector" else REDUCED_FORMS)
    params = compare.system_parameters(path)
    stepped = [n for n, p in params.items() if "integrator" in p]
    subs = {params[n]["substeps"] for n in stepped}
    assert len(subs) == 1, "the monolithic reference takes one substep count"
    nsub = int(subs.pop())
    ref = Reference(path)
    at = ref.columns(ref.solve(t_end))
    key = COUPLING_KEY
    mono: dict[tuple[str, float], float] = {}
    rows: list[dict[str, Any]] = []
    for integ, coupling, order in forms:
        for dt in dts:
            if (integ, dt) not in mono:
                grid = FixedStep(ref.rhs, ref.x0(), integ, dt, t_end, nsub)
                t = np.arange(grid.X.shape[1]) * dt
                mono[integ, dt] = float(np.max(np.abs(ref.columns(grid)(t)[key] - at(t)[key])))
            sets = [f"run.dt={dt}", f"run.t_end={t_end}", f"coordinator.coupling={coupling}",
                    *([f"coordinator.coupling_order={order}"] if order else []),
                    *(f"subsystem.{n}.parameters.integrator={integ}" for n in stepped)]
            s, cols = compare.run(path, sets, work_dir)
            e = np.abs(cols[key] - at(cols["t"])[key])
            err, late = float(np.max(e)), float(np.max(e[cols["t"] >= cols["t"][-1] / 2 - 1e-12]))
            rows.append({"integrator": integ, "coupling": coupling, "order": order, "dt": dt, "status": s.status,
                         "steps": s.steps, "err": err, "late_err": late, "monolithic_err": mono[integ, dt],
                         "ratio": err / mono[integ, dt], "passes_per_step": s.coupling_passes_per_step,
                         "unconverged_steps": s.coupling_unconverged_steps, "max_defect": s.coupling_max_defect,
                         "round_trips_per_step": s.round_trips_per_step})
    add_coupling_orders(rows)
    return {"setup": {"system": path.name, "key": key, "t_end": t_end, "substeps": nsub,
                      "integrated": stepped, "zquery": "window", "transport": "memory",
                      "monolithic": "the same integrator on the index-reduced reference, same dt and substeps"},
            "rows": rows}


def add_coupling_orders(rows: Sequence[dict[str, Any]]) -> None:
    """``observed_order`` (of ``err``) and ``late_order`` (of ``late_err``, the max over the second half of the
    run) of each row against the next finer dt of its (integrator, coupling, order)."""
    for r in rows:
        finer = [x for x in rows if (x["integrator"], x["coupling"], x["order"]) ==
                 (r["integrator"], r["coupling"], r["order"]) and x["dt"] < r["dt"]]
        if finer and r["status"] == "completed":
            f = max(finer, key=lambda x: x["dt"])
            if f["status"] == "completed":
                r["observed_order"] = compare.order(r["err"], f["err"], r["dt"] / f["dt"])
                r["late_order"] = compare.order(r["late_err"], f["late_err"], r["dt"] / f["dt"])


def _span(rows: Sequence[dict[str, Any]], key: str) -> str:
    """min-max of ``key`` over the rows that have it."""
    v = [r[key] for r in rows if key in r]
    return f"{min(v):.2f}-{max(v):.2f}" if v else ""


def coupling_markdown(table: dict[str, Any]) -> str:
    """One row per integrator and form, the dts side by side: max error (times the monolithic error), the
    observed orders (of the max error, and of the max error over the second half of the run), passes per
    step, and the steps kept unsettled (iterate) at each dt."""
    dts = sorted({r["dt"] for r in table["rows"]}, reverse=True)
    lines = ["| integrator | coupling | " + " | ".join(f"err dt={dt:g} (x mono)" for dt in dts) +
             " | order | late order | passes/step | unsettled steps |",
             "|---|---|" + "---|" * len(dts) + "---|---|---|---|"]
    for integ, form, order in dict.fromkeys((r["integrator"], r["coupling"], r["order"]) for r in table["rows"]):
        sel = sorted((r for r in table["rows"] if (r["integrator"], r["coupling"], r["order"]) == (integ, form, order)),
                     key=lambda r: -r["dt"])
        cells = [f"{r['err']:.2e} ({r['ratio']:.3g})" + ("" if r["status"] == "completed" else f" {r['status']}")
                 for r in sel]
        spans = [_span(sel, k) for k in ("observed_order", "late_order", "passes_per_step")]
        lines.append(f"| {integ} | {form if form == 'hold' else f'{form} {order}'} | " + " | ".join(cells) + " | "
                     + " | ".join(spans) + " | " + "/".join(str(r["unconverged_steps"]) for r in sel) + " |")
    mono = sorted({(r["integrator"], r["dt"], r["monolithic_err"]) for r in table["rows"]})
    lines += ["", "monolithic (same integrator, full knowledge): " + "; ".join(
        f"{i} dt={dt:g}: {e:.2e}" for i, dt, e in mono)]
    return "\n".join(lines)


def coupling_tables(forms: Sequence[str] = ("vector", "reduced"), **kw: Any) -> dict[str, Any]:
    return {form: coupling_table(form, **kw) for form in forms}


def coupling_text(tables: dict[str, Any]) -> str:
    return "\n\n".join(f"**{form} form** (`{t['setup']['system']}`, first {t['setup']['t_end']:g} s, max err of "
                       f"{t['setup']['key']}; in brackets: times the monolithic error)\n\n" + coupling_markdown(t)
                       for form, t in tables.items())


def main(argv: Sequence[str] | None = None) -> int:
    args = list(argv or [])
    coupling = coupling_tables()
    if "--coupling" in args:
        print(coupling_text(coupling))
        return 0
    table = accuracy_table()
    table["coupling"] = coupling
    JSON_PATH.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(markdown(table))
    r = table["reference"]
    print("\nconsistent outlet flows at t = 0: " + ", ".join(f"{v:.15g}" for v in r["z0"]) + " g/s")
    e = r["end"]
    print(f"reference at t = {table['setup']['t_end']:g} s: p = {e['A.p']:.4g} bar (T_sat = {r['t_sat_end']:.2f} C), "
          f"mdot_A = {e['z.merge_A']:.4g} g/s, mdot_B = {e['z.merge_B']:.4g} g/s, mdot_line = {e['line.mdot']:.4g} g/s")
    print("\nCoupling forms:\n\n" + coupling_text(coupling))
    print(f"\nwritten: {JSON_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

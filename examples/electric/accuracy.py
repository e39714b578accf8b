"""The electrical node against monolithic full-knowledge solutions, in its scalar and its vector form.

Run ``python examples/electric/accuracy.py``: it prints the table of examples/electric/README.md and
writes ``accuracy.json`` next to this file.

The references know every branch's equations (restated here from ``services/electric.py``) and the
parameters of the system files, and reduce the index by hand:

* scalar form (inductive cutset, index 2): differentiating i1 + i2 + i3 = i_s once gives
  sum_j (v - R_j i_j - E_j - vd_j) / L_j = i_s', so v = (i_s' + sum_j (R_j i_j + E_j + vd_j) / L_j) /
  sum_j 1 / L_j; integrate the branch states with that v;
* vector form (capacitor group): the capacitors without series resistance share v, so the node has one
  capacitance sum_k C_k; Kirchhoff's current law gives v' = (i_s - i_L - sum (v - v_c3) / R_s3 -
  sum_k (G_k v + I_D(v))) / sum_k C_k, and each branch current follows from v and v'.

Both use ``solve_ivp(method="Radau", rtol=1e-10, atol=1e-12)``. The co-simulation starts from the same
consistent point (the initial z in the system files is the one computed here; a test checks it).

The coupling table compares the coupling forms (``coordinator.coupling``: hold, extrapolate, iterate) with
heun and rk4 in every branch (substeps as the files have them, 4) against the Radau reference and against
the same integrator applied monolithically to the index-reduced reference with the same dt and substeps
(what the branches' integrator could give without the coupling): the max error of the node voltage, the
observed order between consecutive dts, and the passes per step. ``python examples/electric/accuracy.py
--coupling`` prints only that table.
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

SCALAR, VECTOR = HERE / "scalar.toml", HERE / "vector.toml"
JSON_PATH = HERE / "accuracy.json"
DTS = (0.1, 0.01)


def diode(v: float, i_s: float, v_t: float) -> float:
    x = v / v_t
    return i_s * math.expm1(x) if x <= 40.0 else i_s * (math.exp(40.0) * (1.0 + x - 40.0) - 1.0)


def source(p: dict[str, Any], t: float, k: int = 0) -> float:
    """d^k i_s / dt^k."""
    s = p["I1"] * p["w"] ** k * math.sin(p["w"] * t + p["phi"] + k * math.pi / 2)
    return s + (p["I0"] if k == 0 else 0.0)


# -- scalar form: inductive branches only --------------------------------------------------------------
class ScalarReference:
    """States: (i_j, vd_j) per inductive branch; v from the index-reduced Kirchhoff law."""

    def __init__(self, path: Path = SCALAR) -> None:
        params = compare.system_parameters(path)
        self.src = next(p for p in params.values() if p["class"] == "CurrentSource")
        self.names = [n for n, p in params.items() if p["class"] == "InductiveBranch"]
        self.br = [params[n] for n in self.names]

    def v(self, t: float, x: np.ndarray) -> float:
        num = source(self.src, t, 1)
        for j, b in enumerate(self.br):
            num += (b["R"] * x[2 * j] + b["E"] + x[2 * j + 1]) / b["L"]
        return num / sum(1.0 / b["L"] for b in self.br)

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        v = self.v(t, x)
        dx = np.zeros_like(x)
        for j, b in enumerate(self.br):
            i, vd = x[2 * j], x[2 * j + 1]
            dx[2 * j] = (v - b["R"] * i - b["E"] - vd) / b["L"]
            if b["diode"]:
                dx[2 * j + 1] = (i - diode(vd, b["I_s"], b["V_T"])) / b["C_d"]
        return dx

    def x0(self) -> np.ndarray:
        return np.array([v for b in self.br for v in (b["i0"], b["vd0"] if b["diode"] else 0.0)], dtype=float)

    def consistency(self) -> float:
        """g(0) = sum i_j(0) - i_s(0): zero for a consistent start."""
        return float(sum(b["i0"] for b in self.br) - source(self.src, 0.0))

    def solve(self, t_end: float) -> Any:
        return compare.radau(self.rhs, t_end, self.x0())

    def columns(self, sol: Any):
        def at(t: np.ndarray) -> dict[str, np.ndarray]:
            X = sol.sol(t)
            out = {"z.node": np.array([self.v(tk, X[:, k]) for k, tk in enumerate(t)])}
            for j, n in enumerate(self.names):
                out[f"{n}.i"] = X[2 * j]
            out["g"] = sum(X[2 * j] for j in range(len(self.names))) - np.array([source(self.src, tk) for tk in t])
            return out
        return at


# -- vector form: capacitive branches decide the voltage -------------------------------------------------
class VectorReference:
    """States: v (the capacitors without series resistance), v_c of each with one, i_L of each inductor."""

    def __init__(self, path: Path = VECTOR) -> None:
        params = compare.system_parameters(path)
        self.src = next(p for p in params.values() if p["class"] == "CurrentSource")
        caps = [(n, p) for n, p in params.items() if p["class"] == "CapacitiveBranch"]
        self.stiff = [(n, p) for n, p in caps if p["R_s"] == 0]
        self.series = [(n, p) for n, p in caps if p["R_s"] > 0]
        self.ind = [(n, p) for n, p in params.items() if p["class"] == "InductiveBranch"]
        assert self.stiff and not any(p["diode"] for _, p in self.ind)

    def _leak(self, p: dict[str, Any], v: float) -> float:
        return p["G_leak"] * v + (diode(v, p["I_s"], p["V_T"]) if p["diode"] else 0.0)

    def split(self, t: float, x: np.ndarray) -> tuple[float, dict[str, float]]:
        """v' and every capacitive branch's current at state x."""
        v, ns = x[0], len(self.series)
        vc, iL = x[1:1 + ns], x[1 + ns:]
        i_series = {n: (v - vc[k]) / p["R_s"] for k, (n, p) in enumerate(self.series)}
        rest = source(self.src, t) - float(np.sum(iL)) - sum(i_series.values()) - \
            sum(self._leak(p, v) for _, p in self.stiff)
        dv = rest / sum(p["C"] for _, p in self.stiff)
        currents = {n: p["C"] * dv + self._leak(p, v) for n, p in self.stiff}
        return dv, {**currents, **i_series}

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        dv, cur = self.split(t, x)
        v, ns = x[0], len(self.series)
        d_vc = [cur[n] / p["C"] for n, p in self.series]
        d_iL = [(v - p["R"] * x[1 + ns + k] - p["E"]) / p["L"] for k, (_, p) in enumerate(self.ind)]
        return np.array([dv, *d_vc, *d_iL])

    def x0(self) -> np.ndarray:
        v0 = [p["v0"] for _, p in self.stiff]
        assert max(v0) == min(v0), "the capacitors without series resistance must start at one voltage"
        return np.array([v0[0], *(p["v0"] for _, p in self.series), *(p["i0"] for _, p in self.ind)], dtype=float)

    def initial_z(self) -> dict[str, float]:
        return self.split(0.0, self.x0())[1]

    def solve(self, t_end: float) -> Any:
        return compare.radau(self.rhs, t_end, self.x0())

    def columns(self, sol: Any):
        def at(t: np.ndarray) -> dict[str, np.ndarray]:
            X = sol.sol(t)
            ns = len(self.series)
            out: dict[str, np.ndarray] = {f"{n}.v": X[0] for n, _ in self.stiff}
            cur = [self.split(tk, X[:, k])[1] for k, tk in enumerate(t)]
            for n, _ in (*self.stiff, *self.series):
                out[f"z.node_{n}"] = np.array([c[n] for c in cur])
            for k, (n, _) in enumerate(self.ind):
                out[f"{n}.i"] = X[1 + ns + k]
            return out
        return at


KEYS = {"scalar": ("z.node", "L1.i", "L2.i", "L3.i"),
        "vector": ("C1.v", "L.i", "z.node_C1", "z.node_C2", "z.node_C3")}


def accuracy_table(forms: Sequence[str] = ("scalar", "vector"), dts: Sequence[float] = DTS,
                   t_end: float | None = None, work_dir: Path | None = None) -> dict[str, Any]:
    """Co-simulate each form at each dt (memory transport, window z-query) and compare with its reference."""
    rows: list[dict[str, Any]] = []
    refs: dict[str, Any] = {}
    for form in forms:
        path = SCALAR if form == "scalar" else VECTOR
        from cosim_bus.config import load_system

        horizon = t_end or load_system(path).config.run.t_end
        ref = ScalarReference(path) if form == "scalar" else VectorReference(path)
        sol = ref.solve(horizon)
        at = ref.columns(sol)
        grid = np.linspace(0.0, horizon, 1001)
        info: dict[str, Any] = {"status": sol.status, "nfev": int(sol.nfev)}
        if form == "scalar":
            info["max_abs_g"] = float(np.max(np.abs(at(grid)["g"])))
            info["z0"] = float(at(np.array([0.0]))["z.node"][0])
        else:
            info["z0"] = ref.initial_z()
        refs[form] = info
        for dt in dts:
            summary, cols = compare.run(path, [f"run.dt={dt}", f"run.t_end={horizon}"], work_dir)
            err = compare.errors(cols, at, KEYS[form])
            rows.append({"form": form, "dt": dt, "status": summary.status, "steps": summary.steps,
                         "converged": summary.converged, "index": summary.index,
                         "late_max_abs_g": summary.late_max_abs_g, **err})
    for form in forms:
        compare.add_orders([r for r in rows if r["form"] == form], KEYS[form])
    return {"setup": {"reference": "solve_ivp Radau, rtol 1e-10, atol 1e-12, index reduced by hand",
                      "zquery": "window", "transport": "memory"}, "reference": refs, "rows": rows}


LATE = {"scalar": ("z.node", "L3.i"), "vector": ("C1.v", "z.node_C2")}


def markdown(table: dict[str, Any]) -> str:
    out = []
    for form in ("scalar", "vector"):
        sel = [r for r in table["rows"] if r["form"] == form]
        if sel:
            out.append(f"**{form} form** (`{form}.toml`, {compare.constraints_text(sel[0]['index'])})\n\n"
                       + compare.error_table(sel, KEYS[form], LATE[form]))
    return "\n\n".join(out)


# -- coupling forms ----------------------------------------------------------------------------------------
#: (integrator, coupling form, coupling order) of the coupling table
COUPLING_FORMS = compare.COUPLING_FORMS
COUPLING_DTS = (0.1, 0.05, 0.025)
#: the column of each form the coupling table compares (the node voltage)
COUPLING_KEY = {"scalar": "z.node", "vector": "C1.v"}


def coupling_table(form: str = "scalar", dts: Sequence[float] = COUPLING_DTS,
                   forms: Sequence[tuple[str, str, int]] = COUPLING_FORMS, t_end: float | None = None,
                   work_dir: Path | None = None) -> dict[str, Any]:
    """Max |COUPLING_KEY - reference| per coupling form, integrator and dt, beside the same integrator applied
    monolithically to the index-reduced reference (same dt and substeps); observed orders between
    consecutive dts; passes per step. Every branch's integrator is overridden, its substeps kept."""
    from cosim_bus.config import load_system

    path = SCALAR if form == "scalar" else VECTOR
    horizon = t_end or load_system(path).config.run.t_end
    ref = ScalarReference(path) if form == "scalar" else VectorReference(path)
    return compare.coupling_table(path, ref, ref.x0(), COUPLING_KEY[form], forms, dts, horizon, work_dir=work_dir)


def coupling_tables(forms: Sequence[str] = ("scalar", "vector"), **kw: Any) -> dict[str, Any]:
    return {form: coupling_table(form, **kw) for form in forms}


def coupling_text(tables: dict[str, Any]) -> str:
    return "\n\n".join(f"**{form} form** (`{t['setup']['system']}`, max err of {t['setup']['key']}; in brackets: "
                       f"times the monolithic error)\n\n" + compare.coupling_markdown(t) for form, t in tables.items())


def notes(table: dict[str, Any]) -> str:
    """The consistent starts of the references, then the coupling tables."""
    s = table["reference"]["scalar"]
    return (f"\nscalar: consistent v(0) = {s['z0']:.15g}; reference max|g| {s['max_abs_g']:.1e}\n"
            "vector: consistent currents at t = 0: " +
            ", ".join(f"{k} = {v:.15g}" for k, v in table["reference"]["vector"]["z0"].items()) +
            "\n\nCoupling forms:\n\n" + coupling_text(table["coupling"]))


def main(argv: Sequence[str] | None = None) -> int:
    return compare.main(argv, JSON_PATH, coupling_tables, accuracy_table, markdown, notes, coupling_text)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Accuracy of the co-simulated paper example against a monolithic full-knowledge solution.

Run ``python examples/paper/accuracy.py`` from anywhere: it prints a markdown table and writes
``examples/paper/accuracy.json`` next to this file.

The reference knows both models (the equations of ``services/paper_a.py`` and ``services/paper_b.py``,
restated below) and reduces the index by hand. g = yA + yB = 0 is an index-3 constraint; differentiating
twice gives yA'' + yB'' = 0, i.e.

    -xA1 - xA2 - xA3 + fct(z) - xB1 - 2 xB2 - xB3 + z = 0,

which fixes z from the state (uniquely for fct = atan or linear: fct(z) + z is strictly increasing with
slope >= 1). The reference integrates x' = f(x, z(x)) with Radau (rtol 1e-10, atol 1e-12), solving for z
inside the right-hand side. xA(0) = (1, 1, 1), xB(0) = (-1, -1, -1) satisfy g = g' = 0, and z(0) follows
from the algebraic equation; the co-simulation starts from that same z(0), so what is compared is the
discretization error of the coupled scheme, not a start-up transient.

The co-simulation is the paper's system file (``fig9b.toml``: lambda = 0.5, n = 20, eps0 = 1) with
``--set`` style overrides for fct, the integrator of both subsystems, dt and z(0), and exact z-queries
(the reference form of the coordinator's iteration, ``coordinator.zquery = "exact"``).

The second table compares the coupling forms (``coordinator.coupling``: hold, extrapolate, iterate) with
the same integrator applied monolithically to the index-reduced system (full knowledge, same dt): how far
each form is from what the subsystems' integrators could give, its observed order, and its passes per step.
``python examples/paper/accuracy.py --coupling`` prints only that table.

``python examples/paper/accuracy.py --stability`` prints the stability table of docs/algorithm.md (section 7,
"Stability of extrapolation": hold and extrapolate on the paper's cases per lambda), and with ``--write`` puts
it in the doc between its markers.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

HERE = Path(__file__).resolve().parent
BASE_CASE = HERE / "fig9b.toml"
JSON_PATH = HERE / "accuracy.json"

T_END = 10.0
LAMBDA, N_ITER, EPS0 = 0.5, 20, 1.0
XA0 = (1.0, 1.0, 1.0)
XB0 = (-1.0, -1.0, -1.0)
#: fct of subsystem A, as in services/paper_a.py (only those for which z(x) is unique)
FCT: dict[str, Callable[[float], float]] = {"atan": math.atan, "linear": lambda u: u}

FCTS = ("atan", "linear")
DTS = (0.1, 0.01)
INTEGRATORS = ("euler", "heun", "rk4")


# -- the monolithic reference ------------------------------------------------------------------------
def algebraic_z(x: Sequence[float], fct: str) -> float:
    """z solving yA'' + yB'' = 0 at the state x = (xA1, xA2, xA3, xB1, xB2, xB3).

    The residual r(z) = c + fct(z) + z has slope >= 1, so the root lies within |r(z0)| of any z0.
    """
    f = FCT[fct]
    xa1, xa2, xa3, xb1, xb2, xb3 = x
    c = -xa1 - xa2 - xa3 - xb1 - 2.0 * xb2 - xb3

    def r(z: float) -> float:
        return c + f(z) + z

    z0 = float(-0.5 * c)  # exact for fct = linear
    r0 = r(z0)
    if r0 == 0.0:
        return z0
    w = abs(r0) * (1.0 + 1e-12) + 1e-300
    return float(brentq(r, z0 - w, z0 + w, xtol=1e-15, rtol=4.0 * np.finfo(float).eps))


def rhs(_t: float, x: np.ndarray, fct: str) -> np.ndarray:
    """x' = f(x, z(x)) of both subsystems together (A's and B's equations, full knowledge)."""
    z = algebraic_z(x, fct)
    xa1, xa2, xa3, xb1, xb2, xb3 = x
    return np.array([
        xa2,
        -xa1 - xa2 - xa3 + FCT[fct](z),
        xa1 + xa2,
        xb2,
        -xb1 - 2.0 * xb2 - xb3 + z,
        xb1 + xb2 - z,
    ])


def reference(fct: str, t_end: float = T_END) -> Any:
    """The dense Radau solution of the index-reduced system from the consistent initial state."""
    x0 = np.array([*XA0, *XB0])
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="Radau", rtol=1e-10, atol=1e-12, dense_output=True,
                    args=(fct,))
    if not sol.success:
        raise RuntimeError(f"reference solve failed: {sol.message}")
    return sol


def monolithic_euler(fct: str, dt: float, t_end: float = T_END) -> dict[str, np.ndarray]:
    """Explicit Euler on the index-reduced system x' = f(x, z(x)): A.y, B.y and z on its grid.

    With explicit Euler in both subsystems the co-simulation is this scheme: Euler holds every input
    over the step anyway, and g = g' = 0 stay exact on the grid, so s = 0 is yA'' + yB'' = 0 at x_k.
    """
    x = np.array([*XA0, *XB0])
    out: dict[str, list[float]] = {"A.y": [x[0]], "B.y": [x[3]], "z": [algebraic_z(x, fct)]}
    for _ in range(round(t_end / dt)):
        x = x + dt * rhs(0.0, x, fct)
        out["A.y"].append(x[0])
        out["B.y"].append(x[3])
        out["z"].append(algebraic_z(x, fct))
    return {k: np.array(v) for k, v in out.items()}


def monolithic(fct: str, method: str, dt: float, t_end: float = T_END) -> dict[str, np.ndarray]:
    """``method`` (euler, heun or rk4 of cosim_bus.integrators) on the index-reduced x' = f(x, z(x)), with
    full knowledge: A.y and B.y on its grid. What the subsystems' integrator could give without coupling."""
    from cosim_bus.integrators import get_integrator

    step = get_integrator(method)
    x = np.array([*XA0, *XB0])
    out: dict[str, list[float]] = {"A.y": [x[0]], "B.y": [x[3]]}
    for k in range(round(t_end / dt)):
        x = step(lambda t, v: rhs(t, v, fct), k * dt, x, dt)
        out["A.y"].append(x[0])
        out["B.y"].append(x[3])
    return {k: np.array(v) for k, v in out.items()}


def reference_on_grid(sol: Any, t: np.ndarray, fct: str) -> dict[str, np.ndarray]:
    """A.y, B.y, z and g of the reference at the times t."""
    x = sol.sol(t)
    z = np.array([algebraic_z(x[:, i], fct) for i in range(len(t))])
    return {"A.y": x[0], "B.y": x[3], "z": z, "g": x[0] + x[3]}


# -- the co-simulation -------------------------------------------------------------------------------
def overrides(fct: str, dt: float, integrator: str, z0: float, t_end: float = T_END) -> list[str]:
    """``--set`` strings turning the base case into the accuracy run."""
    return [
        f"subsystem.A.parameters.fct={fct}",
        f"subsystem.A.parameters.integrator={integrator}",
        f"subsystem.B.parameters.integrator={integrator}",
        f"boundary.z.initial={z0!r}",
        f"run.dt={dt!r}",
        f"run.t_end={t_end!r}",
        f"coordinator.lambda={LAMBDA!r}",
        f"coordinator.n={N_ITER}",
        f"coordinator.eps0={EPS0!r}",
        "coordinator.zquery=exact",
    ]


def cosimulate(fct: str, dt: float, integrator: str, z0: float, out_dir: Path,
               coupling: Sequence[str] = ()) -> dict[str, Any]:
    """Run the co-simulation in memory (``coupling``: more ``--set`` strings); return its summary and columns."""
    from cosim_bus.config import load_system
    from cosim_bus.runtime.local import run_memory
    from cosim_bus.runtime.results import read_results

    system = load_system(BASE_CASE, [*overrides(fct, dt, integrator, z0), *coupling])
    summary = run_memory(system, out_dir)
    header, rows = read_results(out_dir / "results.csv")
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    cols = {h: data[:, i] for i, h in enumerate(header)}
    return {"summary": summary, "t": cols["t"], "A.y": cols["A.y"], "B.y": cols["B.y"], "z": cols["z.z"],
            "g": cols["g.g"]}


def accuracy_table(fcts: Sequence[str] = FCTS, dts: Sequence[float] = DTS,
                   integrators: Sequence[str] = INTEGRATORS, work_dir: Path | None = None) -> dict[str, Any]:
    """Max abs errors of A.y, B.y and z over the co-simulation grid, and observed orders.

    ``reference`` holds per fct z(0), the reference's max |g| on the grid, and for each dt
    ``euler_identity_dt<dt>``: max |co-simulation - monolithic_euler| over A.y, B.y and z.

    Each row: fct, dt, integrator, err_Ay, err_By, err_z, max_abs_g (of the co-simulation), status.
    ``orders`` holds, per fct and integrator, log10(err(dt_coarse) / err(dt_fine)) / log10(dt ratio)
    for A.y, B.y and z, between consecutive dts.
    """
    rows: list[dict[str, Any]] = []
    refs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(work_dir) if work_dir is not None else Path(tmp)
        for fct in fcts:
            x0 = np.array([*XA0, *XB0])
            z0 = algebraic_z(x0, fct)
            sol = reference(fct)
            refs[fct] = {"z0": z0, "rhs_evaluations": int(sol.nfev),
                         "max_abs_g": 0.0}
            for dt in dts:
                for integ in integrators:
                    run = cosimulate(fct, dt, integ, z0, base / f"{fct}_{integ}_{dt:g}")
                    ref = reference_on_grid(sol, run["t"], fct)
                    refs[fct]["max_abs_g"] = max(refs[fct]["max_abs_g"], float(np.max(np.abs(ref["g"]))))
                    s = run["summary"]
                    if integ == "euler":
                        mono = monolithic_euler(fct, dt)
                        refs[fct][f"euler_identity_dt{dt:g}"] = max(
                            float(np.max(np.abs(run[k] - mono[k]))) for k in ("A.y", "B.y", "z"))
                    rows.append({
                        "fct": fct, "dt": dt, "integrator": integ, "steps": s.steps, "status": s.status,
                        "err_Ay": float(np.max(np.abs(run["A.y"] - ref["A.y"]))),
                        "err_By": float(np.max(np.abs(run["B.y"] - ref["B.y"]))),
                        "err_z": float(np.max(np.abs(run["z"] - ref["z"]))),
                        "max_abs_g": float(np.max(np.abs(run["g"]))),
                    })
    orders: list[dict[str, Any]] = []
    for fct in fcts:
        for integ in integrators:
            sel = sorted((r for r in rows if r["fct"] == fct and r["integrator"] == integ),
                         key=lambda r: -r["dt"])
            for a, b in itertools.pairwise(sel):
                ratio = math.log10(a["dt"] / b["dt"])
                orders.append({
                    "fct": fct, "integrator": integ, "dt_coarse": a["dt"], "dt_fine": b["dt"],
                    **{f"order_{k}": math.log10(a[f"err_{k}"] / b[f"err_{k}"]) / ratio
                       for k in ("Ay", "By", "z")},
                })
    return {
        "setup": {"base_case": BASE_CASE.name, "t_end": T_END, "lambda": LAMBDA, "n": N_ITER, "eps0": EPS0,
                  "zquery": "exact",
                  "xA0": list(XA0), "xB0": list(XB0),
                  "reference": "solve_ivp Radau, rtol 1e-10, atol 1e-12, index reduced to yA''+yB''=0"},
        "reference": refs,
        "rows": rows,
        "orders": orders,
    }


def order_of(table: dict[str, Any], fct: str, integrator: str, key: str = "Ay") -> float:
    """The observed order of ``key`` between the first two dts."""
    return next(o[f"order_{key}"] for o in table["orders"] if o["fct"] == fct and o["integrator"] == integrator)


def error_of(table: dict[str, Any], fct: str, dt: float, integrator: str, key: str = "Ay") -> float:
    return next(r[f"err_{key}"] for r in table["rows"]
                if r["fct"] == fct and r["dt"] == dt and r["integrator"] == integrator)


def markdown(table: dict[str, Any]) -> str:
    """The table as markdown: errors per run, and the observed order per fct and integrator."""
    lines = ["| fct | dt | integrator | max err A.y | max err B.y | max err z | max\\|g\\| | order A.y | "
             "order B.y | order z |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in table["rows"]:
        o = [x for x in table["orders"] if x["fct"] == r["fct"] and x["integrator"] == r["integrator"]
             and x["dt_fine"] == r["dt"]]
        oa, ob, oz = (f"{o[0][f'order_{k}']:.2f}" if o else "" for k in ("Ay", "By", "z"))
        lines.append(f"| {r['fct']} | {r['dt']:g} | {r['integrator']} | {r['err_Ay']:.2e} | {r['err_By']:.2e} "
                     f"| {r['err_z']:.2e} | {r['max_abs_g']:.1e} | {oa} | {ob} | {oz} |")
    return "\n".join(lines)


#: (integrator, coupling form, coupling order) of the coupling table
FORMS: tuple[tuple[str, str, int], ...] = (
    ("euler", "hold", 0), ("euler", "iterate", 1),
    ("heun", "hold", 0), ("heun", "extrapolate", 1), ("heun", "iterate", 1),
    ("rk4", "hold", 0), ("rk4", "extrapolate", 1), ("rk4", "extrapolate", 2), ("rk4", "iterate", 1),
    ("rk4", "iterate", 2), ("rk4", "iterate", 3),
)
COUPLING_DTS = (0.1, 0.05, 0.025)


def coupling_table(fct: str = "atan", dts: Sequence[float] = COUPLING_DTS,
                   forms: Sequence[tuple[str, str, int]] = FORMS, work_dir: Path | None = None) -> dict[str, Any]:
    """Max |A.y - reference| per coupling form, integrator and dt, beside the same integrator applied
    monolithically (full knowledge, same dt); observed orders between consecutive dts; passes per step."""
    x0 = np.array([*XA0, *XB0])
    z0 = algebraic_z(x0, fct)
    sol = reference(fct)
    mono: dict[tuple[str, float], float] = {}
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(work_dir) if work_dir is not None else Path(tmp)
        for integ, form, order in forms:
            for dt in dts:
                if (integ, dt) not in mono:
                    m = monolithic(fct, integ, dt)
                    t = np.arange(len(m["A.y"])) * dt
                    mono[integ, dt] = float(np.max(np.abs(m["A.y"] - reference_on_grid(sol, t, fct)["A.y"])))
                sets = [f"coordinator.coupling={form}"] + ([f"coordinator.coupling_order={order}"] if order else [])
                run = cosimulate(fct, dt, integ, z0, base / f"{integ}_{form}{order}_{dt:g}", sets)
                ref = reference_on_grid(sol, run["t"], fct)
                s = run["summary"]
                err = float(np.max(np.abs(run["A.y"] - ref["A.y"])))
                rows.append({"integrator": integ, "coupling": form, "order": order, "dt": dt, "status": s.status,
                             "err_Ay": err, "monolithic_err_Ay": mono[integ, dt],
                             "ratio": err / mono[integ, dt], "passes_per_step": s.coupling_passes_per_step,
                             "unconverged_steps": s.coupling_unconverged_steps,
                             "round_trips_per_step": s.round_trips_per_step})
    for r in rows:
        finer = [x for x in rows if (x["integrator"], x["coupling"], x["order"]) == (r["integrator"], r["coupling"],
                                                                                     r["order"]) and x["dt"] < r["dt"]]
        if finer:
            f = max(finer, key=lambda x: x["dt"])
            r["observed_order"] = math.log(r["err_Ay"] / f["err_Ay"]) / math.log(r["dt"] / f["dt"])
    return {"setup": {"fct": fct, "t_end": T_END, "lambda": LAMBDA, "n": N_ITER, "eps0": EPS0, "zquery": "exact",
                      "z0": z0, "monolithic": "the same integrator on the index-reduced system, same dt"},
            "rows": rows}


def coupling_markdown(table: dict[str, Any]) -> str:
    """The coupling table as markdown, one row per form and integrator, the dts side by side."""
    dts = sorted({r["dt"] for r in table["rows"]}, reverse=True)
    head = "| integrator | coupling | " + " | ".join(f"err dt={dt:g} (x mono)" for dt in dts) + \
        " | order | passes/step |"
    lines = [head, "|---|---|" + "---|" * len(dts) + "---|---|"]
    keys = list(dict.fromkeys((r["integrator"], r["coupling"], r["order"]) for r in table["rows"]))
    for integ, form, order in keys:
        sel = sorted((r for r in table["rows"] if (r["integrator"], r["coupling"], r["order"]) == (integ, form, order)),
                     key=lambda r: -r["dt"])
        cells = [f"{r['err_Ay']:.2e} ({r['ratio']:.3g})" + ("" if r["status"] == "completed" else f" {r['status']}")
                 for r in sel]
        orders = [r["observed_order"] for r in sel if "observed_order" in r]
        passes = [r["passes_per_step"] for r in sel]
        name = form if form == "hold" else f"{form} {order}"
        lines.append(f"| {integ} | {name} | " + " | ".join(cells) +
                     f" | {min(orders):.2f}-{max(orders):.2f} | {min(passes):.2f}-{max(passes):.2f} |")
    mono = sorted({(r["integrator"], r["dt"], r["monolithic_err_Ay"]) for r in table["rows"]})
    lines.append("")
    lines.append("monolithic (same integrator, full knowledge): " + "; ".join(
        f"{i} dt={dt:g}: {e:.2e}" for i, dt, e in mono))
    return "\n".join(lines)


#: The stability sweep of docs/algorithm.md, section 7 ("Stability of extrapolation"): the paper's cases, the
#: (integrator, coupling order) rows (order 0: hold) and the lambdas of the columns
STABILITY_CASES = ("fig6c", "fig9b")
STABILITY_ROWS: tuple[tuple[str, int], ...] = (("heun", 0), ("heun", 1), ("heun", 2),
                                               ("rk4", 0), ("rk4", 1), ("rk4", 2))
STABILITY_LAMBDAS = (0.5, 0.3, 0.2, 0.15, 0.1, 0.07, 0.05)
#: A cell is marked ``*`` when the outcome from z0 * (1 +- this) differs from the one from z0
STABILITY_NUDGE = 1e-12
STABILITY_DOC = HERE.parents[1] / "docs" / "algorithm.md"
STABILITY_BEGIN = "<!-- stability table: generated by python examples/paper/accuracy.py --stability -->"
STABILITY_END = "<!-- end of the stability table -->"
INTEGRATOR_NAMES = {"euler": "Euler", "heun": "Heun", "rk4": "RK4"}


def stability_outcome(case: str, integrator: str, order: int, lam: float, t_end: float = 20.0,
                      scale: float = 1.0) -> str:
    """One run of ``case`` (fig6c or fig9b) at dt = 0.1 from its own (inconsistent) start z0 times ``scale``,
    with hold (order 0) or extrapolate: C converged, c completed without converging, d diverged."""
    from cosim_bus.config import load_system
    from cosim_bus.runtime.local import run_memory

    sets = [f"coordinator.lambda={lam!r}", f"run.t_end={t_end!r}", f"subsystem.A.parameters.integrator={integrator}",
            f"subsystem.B.parameters.integrator={integrator}"]
    sets += ["coordinator.coupling=extrapolate", f"coordinator.coupling_order={order}"] if order else []
    if scale != 1.0:
        z0 = load_system(HERE / f"{case}.toml").config.boundaries[0].initial
        sets.append(f"boundary.z.initial={z0 * scale!r}")
    with tempfile.TemporaryDirectory() as tmp:
        s = run_memory(load_system(HERE / f"{case}.toml", sets), Path(tmp))
    return "C" if s.converged else ("c" if s.status == "completed" else "d")


def stability_table(rows: Sequence[tuple[str, int]] = STABILITY_ROWS, lambdas: Sequence[float] = STABILITY_LAMBDAS,
                    t_end: float = 20.0, nudge: float = STABILITY_NUDGE) -> list[dict[str, Any]]:
    """Outcome of hold (order 0) and extrapolate (orders >= 1) on the paper's cases from their own starts, per
    lambda at dt = 0.1: each cell the fig6c (tan) outcome, then the fig9b (atan) one, ``*`` after an outcome
    that the start z0 * (1 + nudge) or z0 * (1 - nudge) changes (decided by round-off, not by the method)."""
    table = []
    for integ, order in rows:
        cells = []
        for lam in lambdas:
            outcomes = []
            for case in STABILITY_CASES:
                got = stability_outcome(case, integ, order, lam, t_end)
                nudged = {stability_outcome(case, integ, order, lam, t_end, 1.0 + sign * nudge) for sign in (1, -1)}
                outcomes.append(got + ("*" if nudged - {got} else ""))
            cells.append(" ".join(outcomes))
        table.append({"integrator": integ, "coupling": "hold" if not order else f"extrapolate {order}",
                      "outcomes": dict(zip((f"{lam:g}" for lam in lambdas), cells))})
    return table


def stability_markdown(rows: list[dict[str, Any]]) -> str:
    """The table as docs/algorithm.md holds it between its markers (``stability_block``)."""
    lams = list(rows[0]["outcomes"])
    lines = ["| integrator | coupling | lambda = " + " | ".join(lams) + " |", "|---|---|" + "---|" * len(lams)]
    for r in rows:
        name = INTEGRATOR_NAMES.get(r["integrator"], r["integrator"])
        lines.append(f"| {name} | {r['coupling']} | " + " | ".join(r["outcomes"].values()) + " |")
    return "\n".join(lines)


def stability_block(doc: str) -> str:
    """What ``doc`` (the text of docs/algorithm.md) holds between the stability table's markers."""
    _, sep, rest = doc.partition(STABILITY_BEGIN + "\n")
    body, sep2, _end = rest.partition(STABILITY_END)
    if not (sep and sep2):
        raise ValueError(f"{STABILITY_DOC.name} has no stability table between {STABILITY_BEGIN} and {STABILITY_END}")
    return body.rstrip("\n")


def write_stability_block(markdown_table: str, path: Path = STABILITY_DOC) -> None:
    """Replace the stability table of docs/algorithm.md (between its markers) by ``markdown_table``."""
    doc = path.read_text(encoding="utf-8")
    old = STABILITY_BEGIN + "\n" + stability_block(doc) + "\n"
    path.write_text(doc.replace(old, STABILITY_BEGIN + "\n" + markdown_table + "\n", 1), encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(argv or [])
    if "--stability" in args:
        table = stability_markdown(stability_table())
        print(table)
        if "--write" in args:
            write_stability_block(table)
            print(f"\nwritten: the stability table of {STABILITY_DOC}")
        return 0
    coupling = coupling_table()
    if "--coupling" in args:
        print(coupling_markdown(coupling))
        return 0
    table = accuracy_table()
    table["coupling"] = coupling
    JSON_PATH.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(markdown(table))
    for fct, ref in table["reference"].items():
        ident = ", ".join(f"dt = {k.removeprefix('euler_identity_dt')}: {v:.1e}" for k, v in ref.items()
                          if k.startswith("euler_identity_dt"))
        print(f"\n{fct}: z(0) = {ref['z0']:.12g}; reference max|g| on the grids {ref['max_abs_g']:.1e}; "
              f"Euler co-simulation vs monolithic explicit Euler, max difference {ident}")
    print("\nCoupling forms (fct = atan, max err of A.y; in brackets: times the monolithic error):\n")
    print(coupling_markdown(coupling))
    print(f"\nwritten: {JSON_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

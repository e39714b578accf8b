"""Time to accuracy: what each coupling form and integrator needs to reach a maximum error of 1e-4 on the
paper example, in macro steps, bus round trips and wall time, over the memory transport and over Zenoh,
beside a monolithic full-knowledge solve (scipy RK45 on the index-reduced model).

    python bench/time_to_accuracy.py [--tol 1e-4] [--write]

The case is the accuracy case of examples/paper/accuracy.py (fct = atan, lambda = 0.5, n = 20, eps0 = 1,
consistent z0, T = 10 s) with the default window z-query. For each form the largest step dt = T / N with
max |A.y - ref| and max |B.y - ref| at or below ``--tol`` on the grid is searched in memory (the error
does not depend on the transport: the Zenoh and memory results are identical); that run is then timed in
memory and over Zenoh (``cosim run``'s embedded topology: the coordinator's session is the router, A and
B ``cosim serve`` children). Times are the run loop (``summary.loop_s``), without start-up.

Prints a markdown table; ``--write`` stores it in bench/README.md (between the markers) and the numbers in
bench/time_to_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_file

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "examples" / "paper"))
import accuracy as acc  # noqa: E402  (examples/paper/accuracy.py: the reference and the case)

T_END = 10.0
FCT = "atan"
#: (integrator, coupling, order)
FORMS = (("heun", "hold", 0), ("rk4", "hold", 0), ("heun", "extrapolate", 1), ("rk4", "extrapolate", 1),
         ("heun", "iterate", 1), ("rk4", "iterate", 2), ("rk4", "iterate", 3))


def sets(dt: float, integ: str, form: str, order: int, z0: float) -> list[str]:
    out = [o for o in acc.overrides(FCT, dt, integ, z0) if not o.startswith("coordinator.zquery")]
    out.append(f"coordinator.coupling={form}")
    if order:
        out.append(f"coordinator.coupling_order={order}")
    return out


def error_at(steps: int, integ: str, form: str, order: int, z0: float, sol: Any, work: Path) -> tuple[float, Any]:
    """max over A.y and B.y of |co-simulation - reference| with N = ``steps``, and the summary (memory)."""
    from cosim_bus.config import load_system
    from cosim_bus.runtime.local import run_memory
    from cosim_bus.runtime.results import read_results

    out = work / f"{integ}_{form}{order}_{steps}"
    summary = run_memory(load_system(acc.BASE_CASE, sets(T_END / steps, integ, form, order, z0)), out)
    header, rows = read_results(out / "results.csv")
    data = np.array(rows).reshape(-1, len(header))
    cols = {h: data[:, i] for i, h in enumerate(header)}
    ref = acc.reference_on_grid(sol, cols["t"], FCT)
    if summary.status != "completed":
        return math.inf, summary
    return max(float(np.max(np.abs(cols[k] - ref[k]))) for k in ("A.y", "B.y")), summary


def fewest_steps(integ: str, form: str, order: int, tol: float, z0: float, sol: Any, work: Path) -> int:
    """The smallest N with error <= tol: doubling from 10, an estimate from the observed order, then a
    bisection between the last failing and the first passing N."""
    lo, hi = 0, 10
    errs: dict[int, float] = {}
    while True:
        errs[hi] = error_at(hi, integ, form, order, z0, sol, work)[0]
        if errs[hi] <= tol:
            break
        lo = hi
        if len(errs) >= 2 and math.isfinite(errs[hi]):
            a, b = sorted(errs)[-2:]
            p = max(0.5, math.log(errs[a] / errs[b]) / math.log(b / a)) if errs[b] > 0 else 1.0
            hi = max(hi + 1, math.ceil(hi * (errs[hi] / tol) ** (1 / p) * 1.02))
        else:
            hi *= 2
    while hi - lo > max(1, hi // 100):  # to 1 % of N
        mid = (lo + hi) // 2
        if error_at(mid, integ, form, order, z0, sol, work)[0] <= tol:
            hi = mid
        else:
            lo = mid
    return hi


def over_zenoh(steps: int, integ: str, form: str, order: int, z0: float, work: Path) -> dict[str, Any]:
    out = work / f"zenoh_{integ}_{form}{order}"
    args = [sys.executable, "-m", "cosim_bus.cli", "run", str(acc.BASE_CASE), "--out", str(out), "--no-plots", "-q"]
    for s in sets(T_END / steps, integ, form, order, z0):
        args += ["--set", s]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"cosim run failed: {proc.stdout}{proc.stderr}")
    return json.loads((out / "summary.json").read_text())


def monolithic_rk45(tol: float, sol: Any) -> dict[str, Any]:
    """scipy's RK45 on the index-reduced model (full knowledge), loosest rtol from a ladder that meets tol."""
    from scipy.integrate import solve_ivp

    x0 = np.array([*acc.XA0, *acc.XB0])
    t = np.linspace(0.0, T_END, 1001)
    ref = acc.reference_on_grid(sol, t, FCT)
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8):
        t0 = time.perf_counter()
        got = solve_ivp(acc.rhs, (0.0, T_END), x0, method="RK45", rtol=rtol, atol=rtol * 1e-3, dense_output=True,
                        args=(FCT,))
        wall = time.perf_counter() - t0
        y = got.sol(t)
        err = max(float(np.max(np.abs(y[0] - ref["A.y"]))), float(np.max(np.abs(y[3] - ref["B.y"]))))
        if err <= tol:
            return {"rtol": rtol, "error": err, "wall_s": wall, "rhs_evaluations": int(got.nfev)}
    raise RuntimeError("RK45 did not reach the tolerance")


def measure(tol: float) -> dict[str, Any]:
    z0 = acc.algebraic_z(np.array([*acc.XA0, *acc.XB0]), FCT)
    sol = acc.reference(FCT)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for integ, form, order in FORMS:
            n = fewest_steps(integ, form, order, tol, z0, sol, work)
            err, mem = error_at(n, integ, form, order, z0, sol, work)
            bus = over_zenoh(n, integ, form, order, z0, work)
            rows.append({"integrator": integ, "coupling": form, "order": order, "steps": n, "dt": T_END / n,
                         "error": err, "passes_per_step": mem.coupling_passes_per_step,
                         "round_trips": bus["round_trips"], "memory_loop_s": mem.loop_s, "zenoh_loop_s": bus["loop_s"]})
            print(f"  {integ} {form} {order}: N = {n}, error {err:.2e}, zenoh {bus['loop_s']:.3f} s", file=sys.stderr)
    best_hold = min(r["zenoh_loop_s"] for r in rows if r["coupling"] == "hold")
    for r in rows:
        r["speedup_vs_best_hold"] = best_hold / r["zenoh_loop_s"]
    return {"tol": tol, "case": "examples/paper/fig9b.toml with fct = atan, lambda = 0.5, n = 20, eps0 = 1, "
            "consistent z0, T = 10 s, window z-query", "python": platform.python_version(),
            "rows": rows, "monolithic_rk45": monolithic_rk45(tol, sol)}


def markdown(res: dict[str, Any]) -> str:
    lines = [f"```\n$ python bench/time_to_accuracy.py --tol {res['tol']:g}\n```", "",
             f"Max error of A.y and B.y at most {res['tol']:g} on the paper example ({res['case']}); CPython "
             f"{res['python']}, 2 cores.", "",
             "| integrator | coupling | macro steps | dt | error | passes/step | bus round trips | memory s | "
             "Zenoh s | vs best hold |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        name = r["coupling"] if r["coupling"] == "hold" else f"{r['coupling']} {r['order']}"
        lines.append(f"| {r['integrator']} | {name} | {r['steps']:,} | {r['dt']:.3g} | {r['error']:.2e} | "
                     f"{r['passes_per_step']:.2f} | {r['round_trips']:,} | {r['memory_loop_s']:.3f} | "
                     f"{r['zenoh_loop_s']:.3f} | {r['speedup_vs_best_hold']:.1f} x |")
    m = res["monolithic_rk45"]
    lines += ["", f"Monolithic, full knowledge (scipy RK45 on the index-reduced model, rtol {m['rtol']:g}): error "
              f"{m['error']:.1e} in {m['wall_s'] * 1e3:.1f} ms ({m['rhs_evaluations']} evaluations)."]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--write", action="store_true", help="store the table in bench/README.md and the JSON file")
    args = ap.parse_args()
    res = measure(args.tol)
    table = markdown(res)
    print(table)
    if args.write:
        results_file.write("time_to_accuracy", "accuracy", "Time to accuracy: the coupling forms", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

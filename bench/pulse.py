"""Error control where the time scale changes: examples/pulse/hammer.toml (a 0.01 s hammer blow on a motion of
period 8.9 s), under error control and with the fixed steps that reach the same error.

    python bench/pulse.py [--tols 1e-3,1e-4,1e-5] [--write]

The reference is the monolithic model the two linked masses make (one mass of 2 on the spring, struck by the
blow: 2 x'' = -x + P(t), the link force z = x''), solved by scipy's DOP853 at rtol 1e-12 with steps below a
tenth of the blow's width around it. The error is the max over A.x, B.x and z at the run's own times. For
each coupling form and estimator: the achieved error, its ratio to tol, the steps kept and redone, the
subsystem passes; beside them the fixed step of the same form that reaches the same error, the fewest steps
found on the form's measured error-against-steps curve (fixed runs of 1,000 to 128,000 steps, interpolated in
log-log between the two that bracket the error). All runs over the memory transport (steps and passes are
what a bus multiplies).
``--write`` puts the table into bench/README.md and the numbers into bench/pulse.json.
"""

from __future__ import annotations

import argparse
import itertools
import math
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import results_file

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASE = ROOT / "examples" / "pulse" / "hammer.toml"
FORMS = (("extrapolate", 1),)
ESTIMATORS = ("doubling", "defect")
FIXED_STEPS = tuple(1000 * 2**i for i in range(8))  # 1,000 .. 128,000


def system_text(adaptive: bool) -> str:
    text = CASE.read_text(encoding="utf-8").replace('"hammer.py:', f'"{CASE.parent / "hammer.py"}:')
    if not adaptive:
        text = "\n".join(line for line in text.splitlines() if not line.startswith(("rtol", "atol")))
    return text


def run(sets: list[str], adaptive: bool, work: Path, name: str) -> tuple[dict[str, Any], np.ndarray, list[str]]:
    from cosim_bus.config import load_system
    from cosim_bus.runtime.local import run_memory
    from cosim_bus.runtime.results import read_results

    path = work / f"{name}.toml"
    path.write_text(system_text(adaptive), encoding="utf-8")
    out = work / name
    summary = run_memory(load_system(path, sets), out)
    if summary.status != "completed":
        raise RuntimeError(f"{name}: {summary.message}")
    header, rows = read_results(out / "results.csv")
    return dict(summary), np.array(rows).reshape(-1, len(header)), header


def reference() -> Any:
    import importlib.util

    from scipy.integrate import solve_ivp

    spec = importlib.util.spec_from_file_location("hammer", CASE.parent / "hammer.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    a = module.HammeredMass(m=1.0, k=1.0, impulse=0.5, at=3.0, width=0.01)

    def rhs(t: float, y: np.ndarray) -> list[float]:
        return [y[1], (-y[0] + a.pulse(t)) / 2.0]

    pieces = [(0.0, 2.9, 0.01), (2.9, 3.1, 0.0005), (3.1, 10.0, 0.01)]
    sols, y0 = [], [1.0, 0.0]
    for t0, t1, most in pieces:
        s = solve_ivp(rhs, (t0, t1), y0, method="DOP853", rtol=1e-12, atol=1e-14, max_step=most, dense_output=True)
        sols.append((t0, t1, s.sol))
        y0 = s.y[:, -1]

    def at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, z = np.empty_like(t), np.empty_like(t)
        for t0, t1, sol in sols:
            m = (t >= t0) & (t <= t1)
            ys = sol(t[m])
            x[m] = ys[0]
            z[m] = (-ys[0] + np.array([a.pulse(v) for v in t[m]])) / 2.0  # z = m_B x''
        return x, z

    return at


def error(data: np.ndarray, header: list[str], ref: Any) -> float:
    t = data[:, 0]
    x, z = ref(t)
    cols = {h: data[:, i] for i, h in enumerate(header)}
    return max(float(np.max(np.abs(cols["A.x"] - x))), float(np.max(np.abs(cols["B.x"] - x))),
               float(np.max(np.abs(cols["z.z"] - z))))


def fewest(curve: list[tuple[int, float]], err: float) -> float:
    """The steps a fixed step needs for ``err``, interpolated log-log on the measured curve (inf beyond it)."""
    for (n0, e0), (n1, e1) in itertools.pairwise(curve):
        if e0 > err >= e1:
            return math.exp(math.log(n0) + (math.log(err) - math.log(e0)) * (math.log(n1) - math.log(n0))
                            / (math.log(e1) - math.log(e0)))
    return float(curve[0][0]) if curve and err >= curve[0][1] else math.inf


def measure(tols: list[float]) -> dict[str, Any]:
    ref = reference()
    rows, curves = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for form, order in FORMS:
            base = [f"coordinator.coupling={form}", f"coordinator.coupling_order={order}"]
            curve = []
            for n in FIXED_STEPS:
                s, data, header = run([*base, f"run.dt={10.0 / n!r}"], False, work, f"fixed_{form}{order}_{n}")
                curve.append((n, error(data, header, ref), s["coupling_passes_per_step"] * s["steps"], s["loop_s"]))
                print(f"  fixed {form} {order}: {n} steps, error {curve[-1][1]:.2e}", file=sys.stderr)
            curves[f"{form} {order}"] = curve
            for estimator in ESTIMATORS:
                for tol in tols:
                    sets = [*base, f"run.rtol={tol!r}", f"run.atol={tol!r}", f"run.estimator={estimator}"]
                    s, data, header = run(sets, True, work, f"{form}{order}{estimator}{tol:g}")
                    err = error(data, header, ref)
                    need = fewest([(n, e) for n, e, _, _ in curve], err)
                    rows.append({"coupling": form, "order": order, "estimator": estimator, "tol": tol, "error": err,
                                 "error_over_tol": err / tol, "steps": s["steps"], "rejected": s["steps_rejected"],
                                 "passes": round(s["coupling_passes_per_step"] * s["steps"]),
                                 "estimate": s["error_estimate_final"], "estimate_of": s["error_estimate_of"],
                                 "dt_smallest": s["dt_smallest"], "dt_largest": s["dt_largest"],
                                 "loop_s": s["loop_s"], "fixed_steps": need,
                                 "steps_over_fixed": s["steps"] / need if math.isfinite(need) else 0.0})
                    print(f"  {form} {order} {estimator} tol {tol:g}: error {err:.2e} ({err / tol:.2f} tol), "
                          f"{s['steps']} steps, fixed {need:.0f}", file=sys.stderr)
    return {"case": "examples/pulse/hammer.toml (RK4 in both masses, lambda = 0.2, n = 20, eps0 = 10, consistent z0, "
            "T = 10 s, the blow 0.01 s wide at t = 3 s)", "python": platform.python_version(), "rows": rows,
            "fixed": {k: [{"steps": n, "error": e, "passes": p, "loop_s": t} for n, e, p, t in v]
                      for k, v in curves.items()}}


def markdown(res: dict[str, Any], tols: list[float]) -> str:
    lines = [f"```\n$ python bench/pulse.py --tols {','.join(f'{t:g}' for t in tols)}\n```", "",
             f"{res['case']}; rtol = atol = tol; error: max over A.x, B.x and z against the monolithic reference; "
             f"CPython {res['python']}, memory transport. *fixed steps*: the fixed step of the same form that "
             "reaches the same error, on the measured curve below.", "",
             "| coupling | estimator | tol | error | error/tol | steps | redone | passes | estimate/error | "
             "smallest .. largest step s | fixed steps | steps / fixed |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
    for r in res["rows"]:
        of = " (inputs)" if r["estimate_of"] == "inputs" else ""
        fixed = f"{r['fixed_steps']:,.0f}" if math.isfinite(r["fixed_steps"]) else "> 128,000"
        lines.append(f"| {r['coupling']} {r['order']} | {r['estimator']}{of} | {r['tol']:g} | {r['error']:.2e} | "
                     f"{r['error_over_tol']:.2f} | {r['steps']} | {r['rejected']} | {r['passes']} | "
                     f"{r['estimate'] / r['error']:.2g} | {r['dt_smallest']:.2g} .. {r['dt_largest']:.2g} | {fixed} | "
                     + (f"{r['steps_over_fixed']:.3f} |" if r["steps_over_fixed"] else
                        f"< {r['steps'] / FIXED_STEPS[-1]:.3f} |"))
    lines += ["", "| fixed steps | " + " | ".join(res["fixed"]) + " |", "|---:|" + "---:|" * len(res["fixed"])]
    curves = list(res["fixed"].values())
    for i, n in enumerate(c["steps"] for c in curves[0]):
        lines.append(f"| {n:,} | " + " | ".join(f"{c[i]['error']:.2e}" for c in curves) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tols", default="1e-3,1e-4,1e-5")
    parser.add_argument("--write", action="store_true", help="write bench/README.md and bench/pulse.json")
    args = parser.parse_args(argv)
    tols = [float(t) for t in args.tols.split(",")]
    res = measure(tols)
    table = markdown(res, tols)
    print(table)
    if args.write:
        results_file.write("pulse", "pulse", "Error control where the time scale changes: a hammer blow", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

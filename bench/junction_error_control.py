"""Error control on every junction example against its monolithic reference, beside the fixed step that
reaches the same error.

    python bench/junction_error_control.py [--tols 1e-3,1e-4] [--cases electric/scalar,...] [--write]

Each case is the example's system file as it is (its integrators, lambda, n, eps0, window z-query) with
``coupling = "extrapolate"`` (order 1), under rtol = atol = tol with step doubling and with the defect. The
error is measured as the tolerance sees it: the largest |value - reference| / (tol + tol |reference|) over
the example's own accuracy keys (examples/<case>/accuracy.py: the node voltage and branch currents, the
grip forces and the arm's position, the merge's flows and pressure) at the run's own times, so that a value
of 1 is the tolerance. The fixed step of the same error is found on a curve of fixed runs (the file's dt
times 8, 4, ..., 1/8), interpolated in log-log between the two that bracket the error. Memory transport.
``--write`` puts the table into bench/README.md and the numbers into bench/junction_error_control.json.
"""

from __future__ import annotations

import argparse
import itertools
import math
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "examples"
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(EXAMPLES))
import compare  # noqa: E402  (examples/compare.py: runs in memory, the references' helpers)
import results_file  # noqa: E402

CASES = ("electric/scalar", "electric/vector", "mechanical/holding", "refrigeration/branch",
         "refrigeration/branch_reduced")
ESTIMATORS = ("doubling", "defect")
#: the fixed-step curve: the file's dt times 2^3, 2^2, ..., 2^-3
SCALES = tuple(2.0 ** (3 - i) for i in range(7))


def reference(case: str) -> tuple[Path, Any, tuple[str, ...], float]:
    """The system file, the reference's columns (a function of t), the keys, t_end."""
    folder, name = case.split("/")
    acc = compare.load(EXAMPLES / folder / "accuracy.py", f"accuracy_{folder}")
    path = EXAMPLES / folder / f"{name}.toml"
    from cosim_bus.config import load_system

    t_end = load_system(path).config.run.t_end
    if folder == "electric":
        ref = acc.ScalarReference(path) if name == "scalar" else acc.VectorReference(path)
        keys = acc.KEYS[name]
    elif folder == "mechanical":
        ref, keys = acc.Reference(), acc.KEYS
    else:
        ref, keys = acc.Reference(), acc.KEYS["vector" if name == "branch" else "reduced"]
    return path, ref.columns(ref.solve(t_end)), tuple(keys), t_end


def scaled_error(cols: dict[str, np.ndarray], at: Any, keys: tuple[str, ...], tol: float) -> float:
    ref = at(cols["t"])
    return max(float(np.max(np.abs(cols[k] - ref[k]) / (tol + tol * np.abs(ref[k])))) for k in keys)


def fewest(curve: list[tuple[int, float]], err: float) -> float:
    for (n0, e0), (n1, e1) in itertools.pairwise(curve):
        if e0 > err >= e1 and not math.isfinite(e0):
            return float(n1)
        if e0 > err >= e1 and e1 > 0:
            return math.exp(math.log(n0) + (math.log(err) - math.log(e0)) * (math.log(n1) - math.log(n0))
                            / (math.log(e1) - math.log(e0)))
    return float(curve[0][0]) if curve and err >= curve[0][1] else math.inf  # (below the coarsest: at most it)


def measure(tols: list[float], cases: tuple[str, ...]) -> dict[str, Any]:
    rows = []
    for case in cases:
        path, at, keys, _ = reference(case)
        from cosim_bus.config import load_system

        dt = load_system(path).config.run.dt
        base = ["coordinator.coupling=extrapolate", "coordinator.coupling_order=1"]
        fixed = []
        for scale in SCALES:
            s, cols = compare.run(path, [*base, f"run.dt={dt * scale!r}"])
            fixed.append((s.steps if s.status == "completed" else 0, cols))
        for tol in tols:
            curve = [(n, scaled_error(cols, at, keys, tol)) for n, cols in fixed if n]
            for estimator in ESTIMATORS:
                s, cols = compare.run(path, [*base, f"run.rtol={tol!r}", f"run.atol={tol!r}",
                                             f"run.estimator={estimator}"])
                err = scaled_error(cols, at, keys, tol) if s.status == "completed" else math.nan
                need = fewest(curve, err) if math.isfinite(err) else math.nan
                rows.append({"case": case, "tol": tol, "estimator": estimator, "status": s.status,
                             "error_over_tol": err, "steps": s.steps, "rejected": s.steps_rejected,
                             "passes": round(s.coupling_passes_per_step * s.steps) if s.steps else 0,
                             "estimate_of": s.error_estimate_of, "dt_smallest": s.dt_smallest,
                             "dt_largest": s.dt_largest, "fixed_steps": need, "message": s.message[:200]})
                print(f"  {case} {estimator} tol {tol:g}: {s.status}, error/tol {err:.2f}, {s.steps} steps "
                      f"({s.steps_rejected} redone), fixed {need:.0f}", file=sys.stderr)
    return {"t_end": "as in each file", "python": platform.python_version(), "rows": rows}


def markdown(res: dict[str, Any], tols: list[float]) -> str:
    lines = [f"```\n$ python bench/junction_error_control.py --tols {','.join(f'{t:g}' for t in tols)}\n```", "",
             "Each junction example as its file has it, coupling extrapolate (order 1), rtol = atol = tol; "
             "*error/tol*: the largest |value - reference| / (tol + tol |reference|) over the example's accuracy "
             f"keys; CPython {res['python']}, memory transport. *fixed steps*: the fixed step (extrapolate 1) of "
             "the same error, interpolated on a curve of seven fixed runs (the file's dt times 8, 4, ..., 1/8).", "",
             "| example | tol | estimator | error/tol | steps | redone | passes | smallest .. largest step s | "
             "fixed steps |", "|---|---:|---|---:|---:|---:|---:|---|---:|"]
    for r in res["rows"]:
        of = " (inputs)" if r["estimate_of"] == "inputs" else ""
        if r["status"] != "completed":
            lines.append(f"| {r['case']} | {r['tol']:g} | {r['estimator']}{of} | {r['status']}: "
                         f"{r['message'][:90]} | {r['steps']} | {r['rejected']} | | | |")
            continue
        fixed = (f"{r['fixed_steps']:,.0f}" if math.isfinite(r["fixed_steps"]) else "more than at dt / 8")
        lines.append(f"| {r['case']} | {r['tol']:g} | {r['estimator']}{of} | {r['error_over_tol']:.2f} | "
                     f"{r['steps']} | {r['rejected']} | {r['passes']} | {r['dt_smallest']:.2g} .. "
                     f"{r['dt_largest']:.2g} | {fixed} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tols", default="1e-3,1e-4")
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--write", action="store_true",
                        help="write bench/README.md and bench/junction_error_control.json")
    args = parser.parse_args(argv)
    tols = [float(t) for t in args.tols.split(",")]
    res = measure(tols, tuple(args.cases.split(",")))
    table = markdown(res, tols)
    print(table)
    if args.write:
        results_file.write("junction_error_control", "junction-error-control",
                           "Error control on the junction examples", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

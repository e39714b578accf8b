"""Error control against a reference: what ``[run] rtol`` / ``atol`` (step doubling, a PI controller) achieve on
the paper example, beside the fixed step that reaches the same error.

    python bench/error_control.py [--tols 1e-3,1e-4,1e-5,1e-6] [--forms rk4:extrapolate:1,...] [--write]

The case is the accuracy case of examples/paper/accuracy.py (fct = atan, lambda = 0.5, n = 20, eps0 = 1,
consistent z0, T = 10 s); the reference is its Radau solution of the index-reduced model, taken at the run's
own times. For each form and tolerance (rtol = atol = tol): the achieved max error over A.y, B.y and z, its
ratio to tol, the steps kept and redone, the subsystem passes, the run's own error estimate against the
achieved error, and the wall time of the loop over Zenoh (``cosim run``, one process per subsystem); beside
it the fewest fixed steps of the same form that reach the same error, and their loop time over Zenoh.
``--write`` puts the table into bench/README.md and the numbers into bench/error_control.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "examples" / "paper"))
sys.path.insert(0, str(HERE))
import accuracy as acc  # noqa: E402  (examples/paper/accuracy.py: the reference and the case)
import results_file  # noqa: E402  (bench/results_file.py)
import time_to_accuracy as tta  # noqa: E402  (the fixed-step search and the runs over Zenoh)

#: (integrator, coupling, order)
FORMS = (("heun", "extrapolate", 1, "doubling"), ("rk4", "extrapolate", 1, "doubling"),
         ("rk4", "iterate", 2, "doubling"), ("rk4", "iterate", 3, "doubling"))


def adaptive_sets(tol: float, integ: str, form: str, order: int, z0: float, estimator: str = "doubling"
                  ) -> list[str]:
    return [*tta.sets(0.1, integ, form, order, z0), f"run.rtol={tol!r}", f"run.atol={tol!r}",
            f"run.estimator={estimator}"]


def cosim_run(sets: list[str], out: Path, transport: str) -> dict[str, Any]:
    args = [sys.executable, "-m", "cosim_bus.cli", "run", str(acc.BASE_CASE), "--out", str(out), "--no-plots", "-q",
            "--transport", transport]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        raise RuntimeError(f"cosim run failed: {proc.stdout}{proc.stderr}")
    return json.loads((out / "summary.json").read_text())


def achieved(out: Path, sol: Any) -> float:
    from cosim_bus.runtime.results import read_results

    header, rows = read_results(out / "results.csv")
    data = np.array(rows).reshape(-1, len(header))
    cols = {h: data[:, i] for i, h in enumerate(header)}
    ref = acc.reference_on_grid(sol, cols["t"], tta.FCT)
    return max(float(np.max(np.abs(cols[k] - ref[r]))) for k, r in (("A.y", "A.y"), ("B.y", "B.y"), ("z.z", "z")))


def measure(tols: list[float], forms: tuple[tuple[str, str, int, str], ...] = FORMS, fixed_too: bool = True
            ) -> dict[str, Any]:
    z0 = acc.algebraic_z(np.array([*acc.XA0, *acc.XB0]), tta.FCT)
    sol = acc.reference(tta.FCT)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for integ, form, order, estimator in forms:
            for tol in tols:
                out = work / f"{integ}{form}{order}{estimator}_{tol:g}"
                bus = cosim_run(adaptive_sets(tol, integ, form, order, z0, estimator), out, "zenoh")
                err = achieved(out, sol)
                fixed = tta.fewest_steps(integ, form, order, err, z0, sol, work) if fixed_too else 0
                fixed_bus = tta.over_zenoh(fixed, integ, form, order, z0, work) if fixed_too else \
                    {"coupling_passes_per_step": float("nan"), "loop_s": float("nan")}
                rows.append({
                    "integrator": integ, "coupling": form, "order": order, "estimator": estimator, "tol": tol,
                    "error": err, "estimate_of": bus["error_estimate_of"],
                    "error_over_tol": err / tol, "steps": bus["steps"], "rejected": bus["steps_rejected"],
                    "passes": round(bus["coupling_passes_per_step"] * bus["steps"]),
                    "estimate": bus["error_estimate_final"], "estimate_over_error": bus["error_estimate_final"] / err,
                    "dt_smallest": bus["dt_smallest"], "dt_largest": bus["dt_largest"],
                    "zenoh_loop_s": bus["loop_s"], "fixed_steps": fixed,
                    "fixed_passes": round(fixed_bus["coupling_passes_per_step"] * fixed) if fixed_too else 0,
                    "fixed_zenoh_loop_s": fixed_bus["loop_s"]})
                print(f"  {integ} {form} {order} {estimator} tol {tol:g}: error {err:.2e} ({err / tol:.2f} tol), "
                      f"{bus['steps']} steps ({bus['steps_rejected']} redone), estimate "
                      f"{bus['error_estimate_final']:.2e} ({bus['error_estimate_of']}), fixed {fixed}", file=sys.stderr)
    return {"case": "examples/paper/fig9b.toml with fct = atan, lambda = 0.5, n = 20, eps0 = 1, consistent z0, "
            "T = 10 s, window z-query", "python": platform.python_version(), "rows": rows}


def markdown(res: dict[str, Any], tols: list[float]) -> str:
    forms = ",".join(dict.fromkeys(f"{r['integrator']}:{r['coupling']}:{r['order']}:{r.get('estimator', 'doubling')}"
                                   for r in res["rows"]))
    lines = [f"```\n$ python bench/error_control.py --tols {','.join(f'{t:g}' for t in tols)} --forms {forms}\n```",
             "",
             f"{res['case']}; rtol = atol = tol; error: max over A.y, B.y and z against the Radau reference; "
             f"CPython {res['python']}, 2 cores. *passes*: subsystem step evaluations (a checked step costs "
             "three: the step and its two halves). *fixed*: the fewest fixed steps of the same form that reach "
             "the same error.", "",
             "| integrator | coupling | estimator | tol | error | error/tol | steps | redone | passes | "
             "estimate/error | loop s (zenoh) | fixed steps | fixed passes | fixed loop s (zenoh) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in res["rows"]:
        of = " (inputs)" if r.get("estimate_of") == "inputs" else ""
        lines.append(f"| {r['integrator']} | {r['coupling']} {r['order']} | {r.get('estimator', 'doubling')}{of} | "
                     f"{r['tol']:g} | {r['error']:.2e} | "
                     f"{r['error_over_tol']:.2f} | {r['steps']} | {r['rejected']} | {r['passes']} | "
                     f"{r['estimate_over_error']:.1f} | {r['zenoh_loop_s']:.2f} | {r['fixed_steps']} | "
                     f"{r['fixed_passes']} | {r['fixed_zenoh_loop_s']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tols", default="1e-3,1e-4,1e-5,1e-6")
    parser.add_argument("--forms", default=",".join(":".join(map(str, f)) for f in FORMS),
                        help="integrator:coupling:order[:estimator], comma-separated (default: %(default)s)")
    parser.add_argument("--no-fixed", action="store_true", help="skip the search for the fixed step of the same "
                        "error (quicker)")
    parser.add_argument("--write", action="store_true", help="write bench/README.md and bench/error_control.json")
    args = parser.parse_args(argv)
    tols = [float(t) for t in args.tols.split(",")]
    forms = tuple((p[0], p[1], int(p[2]), p[3] if len(p) > 3 else "doubling")
                  for p in (item.split(":") for item in args.forms.split(",")))
    res = measure(tols, forms, fixed_too=not args.no_fixed)
    saved = HERE / "error_control.json"
    if args.write and saved.is_file():  # keep the rows of the forms not measured this time
        def key(r: dict[str, Any]) -> tuple[Any, ...]:
            return r["integrator"], r["coupling"], r["order"], r.get("estimator", "doubling"), r["tol"]

        new = {key(r) for r in res["rows"]}
        old = [{**r, "estimator": r.get("estimator", "doubling"), "estimate_of": r.get("estimate_of", "outputs")}
               for r in json.loads(saved.read_text(encoding="utf-8"))["rows"] if key(r) not in new]
        res["rows"] = sorted(old + res["rows"], key=lambda r: (r["estimator"] != "doubling", r["integrator"] != "heun",
                                                            r["coupling"], r["order"], -r["tol"]))
        tols = sorted({r["tol"] for r in res["rows"]}, reverse=True)
    table = markdown(res, tols)
    print(table)
    if args.write:
        results_file.write("error_control", "error-control", "Error control against the reference", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

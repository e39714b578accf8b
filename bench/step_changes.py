"""The sliding law and the coupling polynomials when the macro step changes by 10x: the paper example driven
through the public stepper with prescribed step sequences, against its monolithic reference.

    python bench/step_changes.py [--write]

Error control changes the step from one step to the next (the PI controller by at most 5x up and 0.2x down
per step, a rejection by down to 0.2x again and again). This benchmark makes those changes 10x at once and
asks whether a change itself costs accuracy or kicks the sliding variable: each sequence is run with RK4 in
both subsystems from the consistent start (examples/paper/coupling.toml), lambda = 0.5 fixed in seconds (it
is never tied to the step), the polynomials over the actual, non-uniform past times. Sequences of h = 0.02 s
and H = 10 h = 0.2 s, each after the same start (eight steps from 1e-4 s, doubling, to 0.0255 s: the first
step is held, and its error would dominate): h throughout; H throughout; a jump from h to H after 5 s; a drop
from H to h after 5 s; blocks of one H and ten h, alternating (a 10x change every 0.2 s, 50 changes each way).
The error is the max over A.y, B.y and z at the run's own times against the Radau reference of
examples/paper/accuracy.py; max |s| is over the steps after the first (the sliding surface is reached at
step 0 from the consistent start). ``--write`` puts the table into bench/README.md.
"""

from __future__ import annotations

import argparse
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "examples" / "paper"))
import accuracy as acc  # noqa: E402  (examples/paper/accuracy.py: the reference)
import results_file  # noqa: E402

CASE = ROOT / "examples" / "paper" / "coupling.toml"
h, H = 0.02, 0.2
SEQUENCES: dict[str, list[float]] = {
    "h throughout": [h] * 500,
    "H throughout": [H] * 50,
    "h, then H after 5 s": [h] * 250 + [H] * 25,
    "H, then h after 5 s": [H] * 25 + [h] * 250,
    "one H, ten h, alternating": [H, *([h] * 10)] * 25,
}
#: every sequence starts as error control does: short (the first step is held: no history) and doubling
START = [1e-4 * 2**i for i in range(8)]  # to 0.0255 s
FORMS = (("extrapolate", 1), ("extrapolate", 2), ("iterate", 2), ("iterate", 3))


def drive(form: str, order: int, steps: list[float]) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    """Run the sequence through the stepper (begin / step / accept, the driver's loop, with the steps given).
    Returns the times, the columns and the largest |s| after step 0 (``steps`` after :data:`START`)."""
    from cosim_bus.config import load_system
    from cosim_bus.runtime.coupling import make_coupling
    from cosim_bus.runtime.local import memory_coordinator
    from cosim_bus.runtime.stepper import Stepper

    steps = [*START, *steps]
    system = load_system(CASE, [f"coordinator.coupling={form}", f"coordinator.coupling_order={order}",
                                f"run.dt={steps[0]!r}", f"run.t_end={sum(steps)!r}"])
    co = memory_coordinator(system)
    plan = co.handshake()
    co.coupling = coupling = make_coupling(co.config.coordinator, plan, co.config.run.dt, sources_repeat=True,
                                           startup=False)
    loop = Stepper(co, plan, coupling)
    rows = [loop.start(plan.z0.copy())]
    t, s_max = 0.0, 0.0
    for k, step in enumerate(steps):
        loop.begin(k, t, step, end=t + step)
        rows.append(loop.accept(k, loop.step(k)))
        t = rows[-1][0]
        if k:
            s_max = max(s_max, float(np.max(np.abs(loop.s))))
    data = np.array(rows)
    header = plan.columns()
    return data[:, 0], {name: data[:, i] for i, name in enumerate(header)}, s_max


def measure() -> dict[str, Any]:
    sol = acc.reference("atan", t_end=10.0 + sum(START) + 1e-9)
    rows = []
    for form, order in FORMS:
        for name, steps in SEQUENCES.items():
            t, cols, s_max = drive(form, order, steps)
            ref = acc.reference_on_grid(sol, t, "atan")
            err = max(float(np.max(np.abs(cols[c] - ref[r]))) for c, r in (("A.y", "A.y"), ("B.y", "B.y"),
                                                                               ("z.z", "z")))
            rows.append({"coupling": form, "order": order, "sequence": name, "steps": len(START) + len(steps),
                         "error": err,
                         "max_abs_s": s_max})
            print(f"  {form} {order} {name}: error {err:.2e}, max|s| {s_max:.1e}", file=sys.stderr)
    return {"case": "examples/paper/coupling.toml (RK4, fct = atan, lambda = 0.5, n = 20, eps0 = 1, consistent z0)",
            "python": platform.python_version(), "rows": rows}


def markdown(res: dict[str, Any]) -> str:
    lines = ["```\n$ python bench/step_changes.py\n```", "",
             f"{res['case']}; h = {h:g} s, H = {H:g} s; error: max over A.y, B.y and z against the Radau reference; "
             "*vs H*: the error over that of H throughout (the same form).", "",
             "| coupling | sequence | steps | error | vs H | max \\|s\\| after step 0 |",
             "|---|---|---:|---:|---:|---:|"]
    big = {(r["coupling"], r["order"]): r["error"] for r in res["rows"] if r["sequence"] == "H throughout"}
    for r in res["rows"]:
        lines.append(f"| {r['coupling']} {r['order']} | {r['sequence']} | {r['steps']} | {r['error']:.2e} | "
                     f"{r['error'] / big[(r['coupling'], r['order'])]:.2f} | {r['max_abs_s']:.1e} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write bench/README.md and bench/step_changes.json")
    args = parser.parse_args(argv)
    res = measure()
    table = markdown(res)
    print(table)
    if args.write:
        results_file.write("step_changes", "step-changes", "The macro step changing by 10x", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

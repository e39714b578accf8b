"""The end stop's event, handled where it happens or at the step's end, against the exact solution.

    python examples/fmu/events.py [--fmu examples/fmu/end_stop.fmu]

u = 0.7 drives the position to the stop at x = 1 at t = 1/0.7 s, inside a step of 0.1 s; then
x = 1 + (u/k)(1 - exp(-k (t - t_c))). Prints the largest error over 30 steps (RK4, 10 substeps) with
``events = "located"`` and with ``events = "at-steps"``. Build the FMU first: python examples/fmu/build.py
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from cosim_bus.fmi import FMU

HERE = Path(__file__).resolve().parent
U, K, DT, STEPS = 0.7, 10.0, 0.1, 30


def exact(t: float) -> float:
    t_c = 1.0 / U
    return U * t if t <= t_c else 1.0 + U / K * (1.0 - math.exp(-K * (t - t_c)))


def largest_errors(fmu: Path) -> dict[str, tuple[float, int]]:
    """For each way of handling events: the largest |x - exact| after each step, and the events handled."""
    out = {}
    for events in ("at-steps", "located"):
        sub = FMU(fmu=str(fmu), events=events, integrator="rk4", substeps=10)
        worst = 0.0
        for n in range(STEPS):
            sub.step(n * DT, DT, {"u": U})
            worst = max(worst, abs(sub.derivatives()["y"][0] - exact((n + 1) * DT)))
        out[events] = (worst, sub.events_handled)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", type=Path, default=HERE / "end_stop.fmu")
    args = ap.parse_args()
    for events, (worst, handled) in largest_errors(args.fmu).items():
        print(f"events = {events!r:11} largest error {worst:.2g} ({handled} event handled)")


if __name__ == "__main__":
    main()

"""What a party holding the coordinator's identity can extract from a budgeted service, and how fast.

``python bench/extraction.py [--seconds S] [--cap N] [--window W]`` drives a service of the paper's subsystem
A (``services/paper_a.py``) with ``--max-queries-per-step N --max-window W`` directly through its request
handler (no network: an upper bound on the rate), as an extractor would:

* **honest-rate**: step as fast as the service steps, asking at each new state for the whole budget of
  trial points (spread over the box around the step's inputs), with the analytic Jacobian where it pays;
* and the tricks the budget refuses: describing the run again with another initial state, trial points
  and window centres far from the trajectory, going back to earlier states for a fresh budget.

It prints, per strategy, the values of y^(q) (and Jacobian entries) answered per second and per step, and
the requests refused. docs/security.md quotes its output.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

from cosim_bus.protocol import DescribeRequest, ErrorReply, StepReply, StepRequest, TopReply, TopRequest, decode, encode
from cosim_bus.runtime.service import QueryBudget, SubsystemService

ROOT = Path(__file__).resolve().parents[1]
RUN = "extract"


def paper_a() -> type:
    spec = importlib.util.spec_from_file_location("paper_a", ROOT / "services" / "paper_a.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.SubsystemA  # type: ignore[no-any-return]


def service(cap: int, window: float) -> SubsystemService:
    s = SubsystemService(paper_a(), "A", run_id=RUN, budget=QueryBudget(max_queries_per_step=cap, max_window=window))
    reply = decode(s.handle(encode(DescribeRequest(run_id=RUN, subsystem="A", parameters={"fct": "tan"}))))
    assert reply.kind == "description", reply
    return s


def count(reply: object) -> tuple[int, int]:
    """(values of y^(q) answered, refused)"""
    if isinstance(reply, StepReply | TopReply):
        return len(reply.top) + sum(len(row) * len(row[0]) for row in reply.jacobian), 0
    assert isinstance(reply, ErrorReply)
    return 0, 1


def honest_rate(seconds: float, cap: int, window: float) -> dict[str, float]:
    s = service(cap, window)
    values = refused = steps = 0
    u, start = 0.3, time.perf_counter()
    while time.perf_counter() - start < seconds:
        spread = [u + window * (2 * i / max(cap - 1, 1) - 1) for i in range(cap)]
        got, no = count(decode(s.handle(encode(StepRequest(run_id=RUN, step=steps, t=0.1 * steps, dt=0.1,
                                                             inputs=[u], points=[[p] for p in spread])))))
        values, refused, steps = values + got, refused + no, steps + 1
    wall = time.perf_counter() - start
    return {"values": values, "per_s": values / wall, "per_step": values / max(steps, 1), "refused": refused,
            "steps": steps}


def tricks(cap: int, window: float) -> list[tuple[str, int, int]]:
    """(trick, values answered, requests refused)"""
    out = []
    s = service(cap, window)
    s.handle(encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[0.3], points=[[0.3]] * cap)))
    values = refused = 0
    for x0 in ([1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [0.0, 5.0, 1.0]):
        reply = decode(s.handle(encode(DescribeRequest(run_id=RUN, subsystem="A",
                                                       parameters={"fct": "tan", "x0": x0}))))
        if isinstance(reply, ErrorReply):
            refused += 1
        else:  # a fresh model at another initial state: its y .. y^(q-1) there, and a fresh budget
            values += sum(len(v) for v in reply.initial)
    out.append(("describe again with another x0", values, refused))
    values = refused = 0
    for point in (50.0, -100.0, 100.0):
        got, no = count(decode(s.handle(encode(TopRequest(run_id=RUN, state=1, points=[[point]])))))
        values, refused = values + got, refused + no
    out.append(("trial points far from the trajectory (u = 50, +-100)", values, refused))
    values = refused = 0
    for k in range(1, 12):  # walk on, then ask again at a state left behind
        s.handle(encode(StepRequest(run_id=RUN, step=k, t=0.1 * k, dt=0.1, inputs=[0.3])))
    s._state = 2  # as a restore to an early checkpoint leaves it
    got, no = count(decode(s.handle(encode(TopRequest(run_id=RUN, state=2, points=[[0.3]])))))
    out.append(("back to a state left behind, for a fresh budget", got, no))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--cap", type=int, default=4, help="--max-queries-per-step of the service")
    ap.add_argument("--window", type=float, default=0.5, help="--max-window of the service")
    args = ap.parse_args()
    r = honest_rate(args.seconds, args.cap, args.window)
    print(f"service: paper A, --max-queries-per-step {args.cap} --max-window {args.window:g} (in memory, no network)")
    print("| strategy | y^(q) values answered | per step | per second | refused |")
    print("|---|---|---|---|---|")
    print(f"| every step's whole budget, stepping as fast as the service steps | {r['values']:,} | "
          f"{r['per_step']:.2f} | {r['per_s']:,.0f} | {r['refused']} |")
    for name, values, refused in tricks(args.cap, args.window):
        print(f"| {name} | {values} | | | {refused} |")


if __name__ == "__main__":
    main()

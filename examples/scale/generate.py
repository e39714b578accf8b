"""A generated system of m identical branches on one node, for the scale benchmark.

    python examples/scale/generate.py M [--form vector|scalar] [--out FILE]

``vector`` (default): m capacitive branches (C_k = 1 + k/m F, leak G_k = 0.2 + 0.3 k/m S) decide the node
voltage, fed by a current source: m boundary variables (the branch currents), m - 1 rows v_1 = v_k
(index 2) and the Kirchhoff row (index 1), an m x m Jacobian. ``scalar``: m inductive branches
(L_k = 0.5 + k/m H, R_k = 1 Ω) and the source: one boundary variable (the node voltage), one row of
index 2 fed to every branch. The initial values are consistent (the voltages start at 0 and the source's
1 A is shared in proportion to C_k, or the branch currents start at i_s(0) / m with the v(0) that
makes g' = 0).

Without ``--out`` the file goes to stdout. ``source`` paths are written relative to the output file's
folder (absolute when printing).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

SERVICES = Path(__file__).resolve().parents[2] / "services" / "electric.py"


def branch_parameters(m: int, form: str) -> list[dict[str, float]]:
    if form == "vector":
        return [{"C": 1.0 + k / m, "G_leak": 0.2 + 0.3 * k / m} for k in range(m)]
    return [{"L": 0.5 + k / m, "R": 1.0, "i0": 1.0 / m} for k in range(m)]


def system_text(m: int, form: str = "vector", services: str | None = None, t_end: float = 1.0) -> str:
    """The TOML text of the system with m branches."""
    if m < 2:
        raise ValueError(f"m must be at least 2, got {m}")
    src = services or SERVICES.as_posix()
    I0, I1, w = 1.0, 0.5, 2.0
    params = branch_parameters(m, form)
    lines = [f"# {m} {'capacitive' if form == 'vector' else 'inductive'} branches and a current source on one "
             f"node ({form} conflict); written by examples/scale/generate.py",
             f'title = "scale: {m} branches, {form} form"', "",
             "[run]", "dt = 0.01", f"t_end = {t_end}", "",
             "[coordinator]", "lambda = 0.2", "n = 5", "eps0 = 1.0", "",
             "[[subsystem]]", 'name = "src"', f'source = "{src}:CurrentSource"',
             f"parameters = {{ I0 = {I0}, I1 = {I1}, w = {w} }}", ""]
    cls = "CapacitiveBranch" if form == "vector" else "InductiveBranch"
    for k, p in enumerate(params):
        text = ", ".join(f"{key} = {value!r}" for key, value in p.items())
        lines += ["[[subsystem]]", f'name = "b{k + 1}"', f'source = "{src}:{cls}"', f"parameters = {{ {text} }}", ""]
    lines += ["[[junction]]", 'name = "node"', 'kind = "common-effort"']
    if form == "scalar":
        # g' = 0 at t = 0: sum_k (v - R_k i_k) / L_k = i_s'(0)
        inv = sum(1.0 / p["L"] for p in params)
        v0 = (I1 * w + sum(p["R"] * p["i0"] / p["L"] for p in params)) / inv
        lines.append(f"initial = {v0!r}")
    lines += ["", "[[junction.bond]]", 'subsystem = "src"', 'flow = "i"', "sign = -1"]
    total = sum(p.get("C", 0.0) for p in params)
    for k, p in enumerate(params):
        lines += ["", "[[junction.bond]]", f'subsystem = "b{k + 1}"', 'effort = "v"', 'flow = "i"']
        if form == "vector":
            lines.append(f"initial = {I0 * p['C'] / total!r}")
    return "\n".join(lines) + "\n"


def write(m: int, path: Path, form: str = "vector", t_end: float = 1.0) -> Path:
    """Write the system to ``path`` with ``source`` relative to its folder."""
    rel = Path(os.path.relpath(SERVICES, path.resolve().parent)).as_posix()
    path.write_text(system_text(m, form, rel, t_end), encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("m", type=int, help="number of branches (>= 2)")
    ap.add_argument("--form", choices=["vector", "scalar"], default="vector")
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--out", type=Path, help="file to write (default: stdout)")
    args = ap.parse_args(argv)
    if args.out is None:
        sys.stdout.write(system_text(args.m, args.form, t_end=args.t_end))
    else:
        print(write(args.m, args.out, args.form, args.t_end))
    return 0


if __name__ == "__main__":
    sys.exit(main())

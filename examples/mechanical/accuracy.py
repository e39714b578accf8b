"""The two chains holding one load against a monolithic full-knowledge solution.

Run ``python examples/mechanical/accuracy.py``: it prints the table of examples/mechanical/README.md and
writes ``accuracy.json`` next to this file.

The reference knows the chains' and the load's equations (restated here from ``services/mechanical.py``)
and the parameters of ``holding.toml``. The rigid connection makes the three end bodies one: with x the
common position, differentiating x_A = x_B = x_load twice gives one acceleration a for all three, and the
force balance of the massless connection gives

    (m_A,end + m_B,end + M) a = (m_A,end + m_B,end + M) g - f_A,end - f_B,end + F0 sin(w t)

(f_end: tension of each chain's last spring). The inner masses follow their own chains with x as the end
position. The forces the connection exerts come out afterwards: z_A = m_A,end a - m_A,end g + f_A,end, and
the same for B and the load. Everything starts at rest with the springs unstretched, which is consistent
with z = 0. ``solve_ivp(method="Radau", rtol=1e-10, atol=1e-12)``.

The coupling table compares the coupling forms (``coordinator.coupling``: hold, extrapolate, iterate) with
heun and rk4 in every body, four substeps per macro step in each (the chains' default; the load's default
of one is raised to four so that one monolithic reference takes the same steps), over the first 2 s: the
max error of A.x against the Radau reference and against the same integrator applied monolithically to
the index-reduced reference with the same dt and substeps (what the bodies' integrator could give without
the coupling), the observed order between consecutive dts, and the passes per step.
``python examples/mechanical/accuracy.py --coupling`` prints only that table.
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

SYSTEM = HERE / "holding.toml"
JSON_PATH = HERE / "accuracy.json"
DTS = (0.01, 0.001)
KEYS = ("A.x", "A.v", "z.grip_A", "z.grip_B", "z.grip_load")


class Reference:
    """States: positions then velocities of the inner masses of every chain, then x and v of the load."""

    def __init__(self, path: Path = SYSTEM) -> None:
        params = compare.system_parameters(path)
        self.chains = [(n, p) for n, p in params.items() if p["class"] == "SpringChain"]
        self.load_name, self.load = next((n, p) for n, p in params.items() if p["class"] == "Load")
        self.inner = [len(p["m"]) - 1 for _, p in self.chains]
        self.n = sum(self.inner)

    @staticmethod
    def tension(p: dict[str, Any], i: int, d: float, dd: float) -> float:
        d0 = (p["d0"] or [0.0] * len(p["m"]))[i]
        hard = 1.0 + (d / d0) ** 2 if d0 > 0 else 1.0
        return p["k"][i] * d * hard + p["c"][i] * dd

    def forces(self, t: float, y: np.ndarray) -> tuple[np.ndarray, float, list[float]]:
        """Accelerations of the inner masses, the common acceleration a, and the end tensions."""
        n = self.n
        pos, vel, x, v = y[:n], y[n:2 * n], y[2 * n], y[2 * n + 1]
        acc, ends, off = np.zeros(n), [], 0
        m_end, f_end = self.load["M"], 0.0
        for (_, p), k in zip(self.chains, self.inner):
            P = [*pos[off:off + k], x]
            V = [*vel[off:off + k], v]
            f = [self.tension(p, i, P[i] - (P[i - 1] if i else 0.0), V[i] - (V[i - 1] if i else 0.0))
                 for i in range(k + 1)]
            for i in range(k):
                acc[off + i] = (p["m"][i] * p["g"] - f[i] + f[i + 1]) / p["m"][i]
            m_end += p["m"][-1]
            f_end += f[-1]
            ends.append(f[-1])
            off += k
        L = self.load
        a = (m_end * L["g"] - f_end + L["F0"] * math.sin(L["w"] * t)) / m_end
        return acc, a, ends

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        acc, a, _ = self.forces(t, y)
        n = self.n
        return np.concatenate([y[n:2 * n], acc, [y[2 * n + 1], a]])

    def solve(self, t_end: float) -> Any:
        return compare.radau(self.rhs, t_end, np.zeros(2 * self.n + 2))

    def columns(self, sol: Any):
        def at(t: np.ndarray) -> dict[str, np.ndarray]:
            Y = sol.sol(t)
            n = self.n
            out = {f"{name}.x": Y[2 * n] for name in [*(c for c, _ in self.chains), self.load_name]}
            out.update({f"{name}.v": Y[2 * n + 1] for name in [*(c for c, _ in self.chains), self.load_name]})
            za, zb, zl = [], [], []
            L = self.load
            for k, tk in enumerate(t):
                _, a, ends = self.forces(tk, Y[:, k])
                (pa, pb) = (p for _, p in self.chains)
                za.append(pa["m"][-1] * (a - pa["g"]) + ends[0])
                zb.append(pb["m"][-1] * (a - pb["g"]) + ends[1])
                zl.append(L["M"] * (a - L["g"]) - L["F0"] * math.sin(L["w"] * tk))
            (na, nb) = (c for c, _ in self.chains)
            out.update({f"z.grip_{na}": np.array(za), f"z.grip_{nb}": np.array(zb),
                        f"z.grip_{self.load_name}": np.array(zl)})
            return out
        return at


def accuracy_table(dts: Sequence[float] = DTS, t_end: float | None = None,
                   work_dir: Path | None = None) -> dict[str, Any]:
    """Co-simulate at each dt (memory transport, window z-query) and compare with the reference."""
    from cosim_bus.config import load_system

    t_end = t_end or load_system(SYSTEM).config.run.t_end
    ref = Reference()
    sol = ref.solve(t_end)
    at = ref.columns(sol)
    grid = np.linspace(0.0, t_end, 401)
    cols = at(grid)
    rows: list[dict[str, Any]] = []
    for dt in dts:
        summary, run = compare.run(SYSTEM, [f"run.dt={dt}", f"run.t_end={t_end}"], work_dir)
        rows.append({"dt": dt, "status": summary.status, "steps": summary.steps, "converged": summary.converged,
                     "index": summary.index, **compare.errors(run, at, KEYS)})
    compare.add_orders(rows, KEYS)
    return {"setup": {"reference": "solve_ivp Radau, rtol 1e-10, atol 1e-12, index reduced by hand",
                      "zquery": "window", "transport": "memory", "t_end": t_end},
            "reference": {"status": sol.status, "nfev": int(sol.nfev),
                          "force_balance": float(np.max(np.abs(cols["z.grip_A"] + cols["z.grip_B"]
                                                                + cols["z.grip_load"]))),
                          "max_abs_x": float(np.max(np.abs(cols["A.x"]))),
                          "max_abs_z": {k: float(np.max(np.abs(cols[k]))) for k in KEYS[2:]}},
            "rows": rows}


def markdown(table: dict[str, Any]) -> str:
    return compare.error_table(table["rows"], KEYS, ("A.x", "z.grip_load"))


# -- coupling forms ----------------------------------------------------------------------------------------
#: (integrator, coupling form, coupling order) of the coupling table
COUPLING_FORMS = compare.COUPLING_FORMS
COUPLING_DTS = (0.01, 0.005, 0.0025)
COUPLING_T_END = 2.0
COUPLING_SUBSTEPS = 4  # in every body (the load's default is 1)
COUPLING_KEY = "A.x"


def coupling_table(dts: Sequence[float] = COUPLING_DTS, forms: Sequence[tuple[str, str, int]] = COUPLING_FORMS,
                   t_end: float = COUPLING_T_END, work_dir: Path | None = None) -> dict[str, Any]:
    """Max |A.x - reference| per coupling form, integrator and dt, beside the same integrator applied
    monolithically to the index-reduced reference (same dt and substeps); observed orders between
    consecutive dts; passes per step. Every body takes the row's integrator and COUPLING_SUBSTEPS."""
    ref = Reference()
    return compare.coupling_table(SYSTEM, ref, np.zeros(2 * ref.n + 2), COUPLING_KEY, forms, dts, t_end,
                                  substeps=COUPLING_SUBSTEPS, work_dir=work_dir)


def notes(table: dict[str, Any]) -> str:
    """The reference's magnitudes and force balance, then the coupling table."""
    r, coupling = table["reference"], table["coupling"]
    return (f"\nreference: max|x| = {r['max_abs_x']:.3g} m, max|z| = " +
            ", ".join(f"{k} {v:.3g} N" for k, v in r["max_abs_z"].items()) +
            f"; force balance of the reference to {r['force_balance']:.1e} N\n"
            f"\nCoupling forms (first {coupling['setup']['t_end']:g} s, max err of A.x; in brackets: times the "
            "monolithic error):\n\n" + compare.coupling_markdown(coupling))


def main(argv: Sequence[str] | None = None) -> int:
    return compare.main(argv, JSON_PATH, coupling_table, accuracy_table, markdown, notes)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""What the examples' accuracy scripts share: run a system file in memory, read its columns, compare them
with a monolithic reference on the co-simulation grid, and print a markdown table; and the table of the
coupling forms (:func:`coupling_table`, :func:`coupling_markdown`), against Radau and against the same
fixed-step integrator applied monolithically (:class:`FixedStep`).

Each ``examples/<name>/accuracy.py`` loads this file by path (:func:`load`), so the scripts run from
anywhere with ``python examples/<name>/accuracy.py``.
"""

from __future__ import annotations

import importlib.util
import inspect
import itertools
import json
import math
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from cosim_bus.config import load_system
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results

#: The reference's tolerances (scipy solve_ivp, Radau).
RTOL, ATOL = 1e-10, 1e-12


def load(path: Path, name: str) -> ModuleType:
    """Import a module from its path without leaving bytecode next to it."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    dont_write, sys.dont_write_bytecode = sys.dont_write_bytecode, True
    try:
        spec.loader.exec_module(module)
    finally:
        sys.dont_write_bytecode = dont_write
    return module


def system_parameters(system: Path) -> dict[str, dict[str, Any]]:
    """{subsystem: its parameters (the file's over the class's defaults), and 'class': the class name}."""
    from cosim_bus.runtime.loader import load_class

    out = {}
    for s in load_system(system).config.subsystems:
        cls = load_class(s.source, system.parent)
        defaults = {n: p.default for n, p in inspect.signature(cls.__init__).parameters.items() if n != "self"}
        out[s.name] = {**defaults, **s.parameters, "class": cls.__name__}
    return out


def radau(rhs: Callable[[float, np.ndarray], np.ndarray], t_end: float, x0: np.ndarray) -> Any:
    """The monolithic reference: ``solve_ivp`` with Radau at RTOL/ATOL, with a dense output."""
    from scipy.integrate import solve_ivp

    return solve_ivp(rhs, (0.0, t_end), x0, method="Radau", rtol=RTOL, atol=ATOL, dense_output=True)


def run(system: Path, overrides: Sequence[str], work_dir: Path | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    """Run ``system`` in memory with ``--set`` style overrides; its summary and results as columns."""
    with tempfile.TemporaryDirectory() as tmp:
        out = (work_dir or Path(tmp)) / "run"
        summary = run_memory(load_system(system, list(overrides)), out)
        header, rows = read_results(out / "results.csv")
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return summary, {h: data[:, i] for i, h in enumerate(header)}


def errors(cols: Mapping[str, np.ndarray], reference: Callable[[np.ndarray], Mapping[str, np.ndarray]],
           keys: Sequence[str]) -> dict[str, float]:
    """max |co-simulation - reference| over the grid for each column in ``keys`` (and ``late <key>``: over
    the second half of the run, after the start-up transient), and max |g| over every constraint
    (``max_abs_g``, ``late max_abs_g``)."""
    t = cols["t"]
    late = t >= t[-1] / 2 - 1e-12
    ref = reference(t)
    out: dict[str, float] = {}
    for k in keys:
        e = np.abs(cols[k] - ref[k])
        out[k], out[f"late {k}"] = float(np.max(e)), float(np.max(e[late]))
    g = np.max(np.abs(np.array([v for k, v in cols.items() if k.startswith("g.")])), axis=0)
    out["max_abs_g"], out["late max_abs_g"] = float(np.max(g)), float(np.max(g[late]))
    return out


def order(coarse: float, fine: float, ratio: float = 10.0) -> float:
    """Observed order between two errors at step sizes ``ratio`` apart."""
    return math.log(coarse / fine) / math.log(ratio) if coarse > 0 and fine > 0 else math.nan


def constraints_text(index: Mapping[str, int]) -> str:
    """A run's constraints and their index (``summary.index``) for a heading: "constraint g (index 3)",
    "constraints a (index 2), b (1)"."""
    items = list(index.items())
    if not items:
        return "no constraints"
    first, *rest = items
    return (f"constraint{'s' if rest else ''} {first[0]} (index {first[1]})"
            + "".join(f", {name} ({r})" for name, r in rest))


def markdown(rows: Sequence[Mapping[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """A table: ``columns`` are (key, heading, format)."""
    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        cells = []
        for key, _, fmt in columns:
            v = r.get(key, "")
            cells.append("" if v == "" or (isinstance(v, float) and math.isnan(v)) else format(v, fmt))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def add_orders(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> None:
    """Give each row after the first ``order <key>`` against the row before it (rows sorted by dt, coarse
    first), for ``key`` and ``late <key>`` of every key, and for max |g|."""
    for a, b in itertools.pairwise(rows):
        ratio = a["dt"] / b["dt"]
        for k in (*keys, "max_abs_g"):
            for kk in (k, f"late {k}"):
                b[f"order {kk}"] = order(a[kk], b[kk], ratio)


def error_table(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], late: Sequence[str]) -> str:
    """dt, max error of each key, max |g|, then the late errors of ``late`` and late max |g|, then orders."""
    cols = [("dt", "dt", "g")] + [(k, f"max err {k}", ".2e") for k in keys] + [("max_abs_g", "max\\|g\\|", ".1e")]
    cols += [(f"late {k}", f"late err {k}", ".2e") for k in late] + [("late max_abs_g", "late max\\|g\\|", ".1e")]
    cols += [(f"order {k}", f"order {k}", ".2f") for k in (keys[0], f"late {late[0]}")]
    return markdown(rows, cols)


# -- coupling forms ----------------------------------------------------------------------------------------
#: (integrator, coupling form, coupling order) of the coupling tables
COUPLING_FORMS: tuple[tuple[str, str, int], ...] = (
    ("heun", "hold", 0), ("heun", "extrapolate", 1), ("heun", "iterate", 1), ("heun", "iterate", 2),
    ("rk4", "hold", 0), ("rk4", "extrapolate", 1), ("rk4", "iterate", 1), ("rk4", "iterate", 2),
    ("rk4", "iterate", 3),
)


class FixedStep:
    """``method`` of cosim_bus.integrators on a reference's index-reduced x' = f(t, x) (full knowledge), with
    the macro step dt and ``substeps`` steps per macro step, as the subsystems take them; ``sol(t)`` gives the
    states on its grid, so the reference's ``columns`` reads it as it reads the Radau solution."""

    def __init__(self, rhs: Callable[[float, np.ndarray], np.ndarray], x0: np.ndarray, method: str, dt: float,
                 t_end: float, substeps: int) -> None:
        from cosim_bus import integrators

        step = integrators.get_integrator(method)
        x, X = np.asarray(x0, dtype=float), [np.asarray(x0, dtype=float)]
        for k in range(round(t_end / dt)):
            x = integrators.substeps(step, rhs, k * dt, x, dt, substeps)
            X.append(x)
        self.dt, self.X = dt, np.array(X).T

    def sol(self, t: np.ndarray) -> np.ndarray:
        return self.X[:, np.rint(np.asarray(t) / self.dt).astype(int)]


def coupling_table(system: Path, ref: Any, x0: np.ndarray, key: str, forms: Sequence[tuple[str, str, int]],
                   dts: Sequence[float], t_end: float, substeps: int | None = None,
                   work_dir: Path | None = None) -> dict[str, Any]:
    """Max |key - reference| per coupling form (integrator, coupling, order of ``forms``) and dt, beside the
    same integrator applied monolithically to the index-reduced reference (same dt and substeps); observed
    orders between consecutive dts; passes per step.

    ``ref`` has ``rhs(t, x)``, ``solve(t_end)`` (the Radau solution) and ``columns(sol)`` (a function of the
    grid t giving the columns); ``x0`` is the start of ``rhs``. Every subsystem with an ``integrator``
    parameter takes the row's integrator; ``substeps``: set in each of them too, or None to keep the files'
    (which must then be one count, the monolithic reference's)."""
    params = system_parameters(system)
    stepped = [n for n, p in params.items() if "integrator" in p]
    if substeps is None:
        subs = {params[n]["substeps"] for n in stepped}
        assert len(subs) == 1, "the monolithic reference takes one substep count"
        nsub, sub_sets = int(subs.pop()), []
    else:
        nsub, sub_sets = substeps, [f"subsystem.{n}.parameters.substeps={substeps}" for n in stepped]
    at = ref.columns(ref.solve(t_end))
    mono: dict[tuple[str, float], float] = {}
    rows: list[dict[str, Any]] = []
    for integ, coupling, c_order in forms:
        for dt in dts:
            if (integ, dt) not in mono:
                grid = FixedStep(ref.rhs, x0, integ, dt, t_end, nsub)
                t = np.arange(grid.X.shape[1]) * dt
                mono[integ, dt] = float(np.max(np.abs(ref.columns(grid)(t)[key] - at(t)[key])))
            sets = [f"run.dt={dt}", f"run.t_end={t_end}", f"coordinator.coupling={coupling}",
                    *([f"coordinator.coupling_order={c_order}"] if c_order else []),
                    *(f"subsystem.{n}.parameters.integrator={integ}" for n in stepped), *sub_sets]
            s, cols = run(system, sets, work_dir)
            e = np.abs(cols[key] - at(cols["t"])[key])
            err, late = float(np.max(e)), float(np.max(e[cols["t"] >= cols["t"][-1] / 2 - 1e-12]))
            rows.append({"integrator": integ, "coupling": coupling, "order": c_order, "dt": dt, "status": s.status,
                         "steps": s.steps, "err": err, "late_err": late, "monolithic_err": mono[integ, dt],
                         "ratio": err / mono[integ, dt], "passes_per_step": s.coupling_passes_per_step,
                         "unconverged_steps": s.coupling_unconverged_steps, "max_defect": s.coupling_max_defect,
                         "round_trips_per_step": s.round_trips_per_step})
    add_coupling_orders(rows)
    return {"setup": {"system": system.name, "key": key, "t_end": t_end, "substeps": nsub,
                      "integrated": stepped, "zquery": "window", "transport": "memory",
                      "monolithic": "the same integrator on the index-reduced reference, same dt and substeps"},
            "rows": rows}


def _kind(row: Mapping[str, Any]) -> tuple[str, str, int]:
    """A coupling row's (integrator, coupling, order)."""
    return row["integrator"], row["coupling"], row["order"]


def add_coupling_orders(rows: Sequence[dict[str, Any]]) -> None:
    """``observed_order`` (of ``err``) and ``late_order`` (of ``late_err``, the max over the second half of the
    run) of each row against the next finer dt of its (integrator, coupling, order)."""
    for r in rows:
        finer = [x for x in rows if _kind(x) == _kind(r) and x["dt"] < r["dt"]]
        if finer and r["status"] == "completed":
            f = max(finer, key=lambda x: x["dt"])
            if f["status"] == "completed":
                r["observed_order"] = order(r["err"], f["err"], r["dt"] / f["dt"])
                r["late_order"] = order(r["late_err"], f["late_err"], r["dt"] / f["dt"])


def _span(rows: Sequence[Mapping[str, Any]], key: str) -> str:
    """min-max of ``key`` over the rows that have it."""
    v = [r[key] for r in rows if key in r]
    return f"{min(v):.2f}-{max(v):.2f}" if v else ""


def coupling_markdown(table: Mapping[str, Any]) -> str:
    """One row per integrator and form, the dts side by side: max error (times the monolithic error), the
    observed orders (of the max error, and of the max error over the second half of the run), passes per
    step, and the steps kept unsettled (iterate) at each dt."""
    dts = sorted({r["dt"] for r in table["rows"]}, reverse=True)
    lines = ["| integrator | coupling | " + " | ".join(f"err dt={dt:g} (x mono)" for dt in dts) +
             " | order | late order | passes/step | unsettled steps |",
             "|---|---|" + "---|" * len(dts) + "---|---|---|---|"]
    for integ, form, c_order in dict.fromkeys(_kind(r) for r in table["rows"]):
        sel = sorted((r for r in table["rows"] if _kind(r) == (integ, form, c_order)), key=lambda r: -r["dt"])
        cells = [f"{r['err']:.2e} ({r['ratio']:.3g})" + ("" if r["status"] == "completed" else f" {r['status']}")
                 for r in sel]
        spans = [_span(sel, k) for k in ("observed_order", "late_order", "passes_per_step")]
        lines.append(f"| {integ} | {form if form == 'hold' else f'{form} {c_order}'} | " + " | ".join(cells) + " | "
                     + " | ".join(spans) + " | " + "/".join(str(r["unconverged_steps"]) for r in sel) + " |")
    mono = sorted({(r["integrator"], r["dt"], r["monolithic_err"]) for r in table["rows"]})
    lines += ["", "monolithic (same integrator, full knowledge): " + "; ".join(
        f"{i} dt={dt:g}: {e:.2e}" for i, dt, e in mono)]
    return "\n".join(lines)


def main(argv: Sequence[str] | None, json_path: Path, coupling: Callable[[], Any],
         accuracy: Callable[[], dict[str, Any]], accuracy_text: Callable[[dict[str, Any]], str],
         notes: Callable[[dict[str, Any]], str], coupling_text: Callable[[Any], str] = coupling_markdown) -> int:
    """An accuracy script's command line. ``--coupling``: print ``coupling_text`` of the coupling table(s) only.
    Otherwise the accuracy table too: write both (the coupling table(s) under "coupling") to ``json_path``,
    print ``accuracy_text`` of it, then ``notes`` of it (the reference's numbers and the coupling table(s))."""
    tables = coupling()
    if "--coupling" in (argv or []):
        print(coupling_text(tables))
        return 0
    table = accuracy()
    table["coupling"] = tables
    json_path.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(accuracy_text(table))
    print(notes(table))
    print(f"\nwritten: {json_path}")
    return 0

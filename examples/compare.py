"""What the examples' accuracy scripts share: run a system file in memory, read its columns, compare them
with a monolithic reference on the co-simulation grid, and print a markdown table.

Each ``examples/<name>/accuracy.py`` loads this file by path (:func:`load`), so the scripts run from
anywhere with ``python examples/<name>/accuracy.py``.
"""

from __future__ import annotations

import importlib.util
import inspect
import itertools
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

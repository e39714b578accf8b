"""What the examples' accuracy scripts share: run a system file in memory, read its columns, compare them
with a monolithic reference on the co-simulation grid, and print a markdown table.

Each ``examples/<name>/accuracy.py`` loads this file by path (:func:`load`), so the scripts run from
anywhere with ``python examples/<name>/accuracy.py``.
"""

from __future__ import annotations

import importlib.util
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


def parameters(system: Path, defaults: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every subsystem's parameters as the file gives them, over the model's defaults (by subsystem)."""
    cfg = load_system(system).config
    return {s.name: {**defaults.get(s.name, {}), **s.parameters} for s in cfg.subsystems}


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

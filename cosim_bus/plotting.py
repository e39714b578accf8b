"""PNG plots of a run directory: z, s, g and the outputs over time (matplotlib, Agg backend).

Each plot has one panel per quantity kind: series that share a unit share a panel (outputs whose unit is
not known are grouped by their output name instead), and every y-axis names the quantity and its unit.
A panel with more than :data:`MAX_SERIES` series draws their envelope (the min..max over the series at each
t, a shaded band), names the first :data:`HEAD` and the last :data:`TAIL` of them and says in its title
which ones are left out ("and 28 more: b3.i .. b30.i"). Legends sit to the right of their panel.

Units come from ``summary.json``: its ``"units"`` field (``{"<results.csv column>": "<unit>"}``, e.g.
``{"A.p": "bar", "z.node": "V", "g.node_sum": "A"}``) when present, then the boundary variables' ``unit``
in the resolved system (``"config"``), and for a hand-written constraint the unit its outputs share.

:func:`build_figures` draws the figures without writing anything, :func:`save_figures` writes them and
:func:`plot_run` does both.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .runtime.results import PLOT_FILES, read_results

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PLOT_FILES", "MAX_SERIES", "HEAD", "TAIL", "RunData", "load_run", "column_units", "build_figures",
           "save_figures", "plot_run"]


#: a panel with more series than this draws their envelope and names only some of them
MAX_SERIES = 8
#: with an envelope, the first HEAD and last TAIL series (in results.csv order) are drawn and named
HEAD = 3
TAIL = 2

_DPI = 110
_PANEL_HEIGHT = 2.6   # inches per panel
_LOG_FLOOR = 1e-17    # log10 |value| of an exact zero is drawn at this floor


@dataclass
class RunData:
    """What the plots of one run directory are drawn from."""

    name: str
    header: list[str]
    data: np.ndarray               # rows of results.csv, one column per header entry
    units: dict[str, str]          # results.csv column -> unit, for the columns whose unit is known
    title: str = ""

    @property
    def t(self) -> np.ndarray:
        return self.data[:, 0]

    def columns(self, kind: str) -> list[int]:
        """Indices of the columns of a kind: ``"z"``, ``"s"``, ``"g"`` or ``"outputs"``."""
        if kind == "outputs":
            return [i for i, h in enumerate(self.header) if "." in h and not h.startswith(("z.", "s.", "g."))]
        return [i for i, h in enumerate(self.header) if h.startswith(kind + ".")]


def column_units(header: Sequence[str], summary: Mapping[str, Any]) -> dict[str, str]:
    """The unit of each results.csv column that ``summary`` (a parsed summary.json) lets one know.

    In order of precedence: ``summary["units"]`` (column -> unit), the boundary variables' ``unit`` in
    ``summary["config"]``, and for a constraint of ``summary["config"]`` the unit that all its outputs and
    boundary variables share (g = b0 + sum B y + sum C z has theirs when they agree). Empty units are left out.
    """
    units: dict[str, str] = {}
    config = summary.get("config") or {}
    for b in config.get("boundary") or []:
        if isinstance(b, Mapping) and b.get("unit") and b.get("name"):
            units[f"z.{b['name']}"] = str(b["unit"])
    given = summary.get("units")
    if isinstance(given, Mapping):
        units.update({str(k): str(v) for k, v in given.items() if v})
    for c in config.get("constraint") or []:
        if not isinstance(c, Mapping) or not c.get("name") or f"g.{c['name']}" in units:
            continue
        terms = [*(c.get("outputs") or {}), *(f"z.{z}" for z in c.get("boundary") or {})]
        found = {units.get(term) for term in terms}
        if terms and len(found) == 1 and None not in found:
            units[f"g.{c['name']}"] = cast(str, found.pop())  # None is not in found
    present = set(header)
    return {k: v for k, v in units.items() if k in present}


def load_run(run_dir: Path) -> RunData:
    """Read ``results.csv`` and (when there is one) ``summary.json`` of a run directory."""
    header, rows = read_results(run_dir / "results.csv")
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    summary: dict[str, Any] = {}
    try:
        loaded = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
        summary = loaded if isinstance(loaded, dict) else {}
    except (OSError, ValueError):
        pass
    title = str((summary.get("config") or {}).get("title") or "")
    return RunData(run_dir.name, header, data, column_units(header, summary), title)


def _groups(run: RunData, kind: str) -> list[tuple[str, str, list[int]]]:
    """The panels of a plot: (quantity, unit, columns), in order of first appearance.

    z, s and g share a panel per unit (one panel when no unit is known); outputs share a panel per unit,
    and outputs with no known unit one per output name.
    """
    order: dict[tuple[str, str], list[int]] = {}
    for c in run.columns(kind):
        unit = run.units.get(run.header[c], "")
        port = run.header[c].split(".", 1)[1]
        key = (unit, "") if unit or kind != "outputs" else ("", port)
        order.setdefault(key, []).append(c)
    panels = []
    for (unit, _port), cols in order.items():
        if kind == "outputs":
            names = list(dict.fromkeys(run.header[c].split(".", 1)[1] for c in cols))
            quantity = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
        else:
            quantity = kind
        panels.append((quantity, unit, cols))
    return panels


def _ylabel(quantity: str, unit: str) -> str:
    return f"{quantity} [{unit}]" if unit else quantity


def _series(ax: Axes, t: np.ndarray, values: np.ndarray, names: list[str]) -> str:
    """Draw the columns of ``values`` on ``ax``; with more than MAX_SERIES, their envelope and a few of them.

    Returns the note naming the series that are only in the envelope ("" when all are drawn).
    """
    n = values.shape[1]
    if n <= MAX_SERIES:
        for j in range(n):
            ax.plot(t, values[:, j], label=names[j], lw=1.2)
        return ""
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)   # an all-NaN row has no min/max
        low, high = np.nanmin(values, axis=1), np.nanmax(values, axis=1)
    ax.fill_between(t, low, high, color="0.6", alpha=0.35, lw=0, label=f"min..max of all {n}")
    shown = [*range(HEAD), *range(n - TAIL, n)]
    for j in shown:
        ax.plot(t, values[:, j], label=names[j], lw=1.1)
    rest = names[HEAD:n - TAIL]
    return f"and {len(rest)} more: {rest[0]} .. {rest[-1]}" if len(rest) > 1 else f"and {rest[0]}"


def _panel(ax: Axes, t: np.ndarray, values: np.ndarray, names: list[str], title: str, ylabel: str) -> None:
    note = _series(ax, t, values, names)
    ax.set_title(title, loc="left", fontsize=9)
    if note:
        ax.set_title(note, loc="right", fontsize=8, color="0.3")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if names:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0)
    else:
        ax.text(0.5, 0.5, "no such columns in results.csv", ha="center", va="center", transform=ax.transAxes,
                color="0.4")


_TITLES = {"z": "boundary variables z", "s": "sliding variables s", "g": "constraints g",
           "outputs": "subsystem outputs y"}


def _figure(run: RunData, kind: str) -> Figure:
    from matplotlib.figure import Figure

    panels = _groups(run, kind) or [(kind if kind != "outputs" else "y", "", [])]
    log = kind in ("s", "g")
    rows = len(panels) * (2 if log else 1)
    fig = Figure(figsize=(8.0, 1.0 + _PANEL_HEIGHT * rows), dpi=_DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    t = run.t
    for i, (quantity, unit, cols) in enumerate(panels):
        names = [run.header[c] for c in cols]
        values = run.data[:, cols]
        what = _TITLES[kind] + ((f" in {unit}" if unit else f": {quantity}") if len(panels) > 1 else "")
        _panel(axes[i], t, values, names, what, _ylabel(quantity, unit))
        if log:
            with np.errstate(divide="ignore", invalid="ignore"):
                logs = np.log10(np.maximum(np.abs(values), _LOG_FLOOR))
            _panel(axes[len(panels) + i], t, logs, names, f"log10 |{kind}|: convergence to round-off"
                   + (f" ({unit})" if len(panels) > 1 else ""),
                   f"log10 |{quantity}|" + (f" ({unit})" if unit else ""))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{_TITLES[kind]} — {run.name}" + (f"\n{run.title}" if run.title else ""), fontsize=10)
    return fig


def build_figures(run_dir: Path) -> dict[str, Figure]:
    """The figures of a run directory, by file name (:data:`PLOT_FILES`), drawn but not saved."""
    run = load_run(run_dir)
    return {f"{kind}.png": _figure(run, kind) for kind in ("z", "s", "g", "outputs")}


def save_figures(figures: Mapping[str, Figure], run_dir: Path) -> list[Path]:
    """Write ``figures`` (file name -> figure) into ``run_dir``; returns the files written."""
    written = []
    for name, fig in figures.items():
        path = run_dir / name
        fig.savefig(path, dpi=_DPI)
        written.append(path)
    return written


def plot_run(run_dir: Path) -> list[Path]:
    """Draw ``z.png``, ``s.png``, ``g.png`` and ``outputs.png`` from ``run_dir/results.csv``.

    s and g get a second panel per unit with log10 |value|, where convergence to round-off is visible.
    Returns the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    return save_figures(build_figures(run_dir), run_dir)

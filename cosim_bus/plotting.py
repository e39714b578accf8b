"""PNG plots of a run directory: z, s, g and the outputs over time (matplotlib, Agg backend).

Each plot has one panel per quantity kind: series that share a unit share a panel (outputs whose unit is
not known are grouped by their output name instead), and every y-axis names the quantity and its unit.
A panel with more than :data:`MAX_SERIES` series draws their envelope (the min..max over the series at each
t, a shaded band), names the first :data:`HEAD` and the last :data:`TAIL` of them and says in its title
which ones are left out ("and 28 more: b3.i .. b30.i"). Legends sit to the right of their panel; their
title says what the series are and their unit ("boundary variables [A]", "sliding variable",
"constraint residual": :func:`legend_title`), their entries name them (``node_b1``, "s of g", ``A.y``:
:func:`series_label`).

The log10 panels of s and g say the level the series settle to ("late max": the max over the second half
of the run; "round-off" only when that is below 1e-13 of the series' scale) and, with a dotted line, that
exact zeros, which have no logarithm, are drawn at 1e-17 (:func:`log_panel_notes`).

Units come from ``summary.json``: its ``"units"`` field (``{"<results.csv column>": "<unit>"}``, e.g.
``{"A.p": "bar", "z.node": "V", "g.node_sum": "A", "s.node_sum": "A"}``, written by the coordinator with
:func:`cosim_bus.runtime.junctions.column_units`: a junction's boundary variables get the unit of its ports)
when present, then the boundary variables' ``unit``
in the resolved system (``"config"``), and for a hand-written constraint the unit its outputs share.

:func:`build_figures` draws the figures without writing anything, :func:`save_figures` writes them and
:func:`plot_run` does both.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .runtime.results import PLOT_FILES, STEP_PLOT, read_results

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PLOT_FILES", "STEP_PLOT", "MAX_SERIES", "HEAD", "TAIL", "RunData", "load_run", "column_units",
           "series_label", "legend_title", "panel_title", "log_panel_notes", "build_figures", "save_figures",
           "plot_run"]


#: a panel with more series than this draws their envelope and names only some of them
MAX_SERIES = 8
#: with an envelope, the first HEAD and last TAIL series (in results.csv order) are drawn and named
HEAD = 3
TAIL = 2

_DPI = 110
_PANEL_HEIGHT = 2.6   # inches per panel
_LOG_FLOOR = 1e-17    # log10 |value| of an exact zero is drawn at this floor
_ROUND_OFF = 1e-13    # a late level below this times the series' scale (at least 1) is round-off


@dataclass
class RunData:
    """What the plots of one run directory are drawn from."""

    name: str
    header: list[str]
    data: np.ndarray               # rows of results.csv, one column per header entry
    units: dict[str, str]          # results.csv column -> unit, for the columns whose unit is known
    title: str = ""
    rejected: list[tuple[float, float]] = dataclasses.field(default_factory=list)  # (t, dt tried), redone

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
    rejected = [(float(r["t"]), float(r["dt"])) for r in summary.get("rejections") or []
                if isinstance(r, Mapping) and all(isinstance(r.get(k), int | float) for k in ("t", "dt"))]
    return RunData(run_dir.name, header, data, column_units(header, summary), title, rejected)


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


#: what the columns of each kind are, in the words of docs/algorithm.md: (one, several)
_ROLES = {"z": ("boundary variable", "boundary variables"), "s": ("sliding variable", "sliding variables"),
          "g": ("constraint residual", "constraint residuals")}


def series_label(column: str) -> str:
    """The legend entry of a results.csv column: ``z.NAME`` and ``g.NAME`` -> "NAME", ``s.NAME`` ->
    "s of NAME" (a sliding variable is named after its constraint); an output keeps its ``SUBSYSTEM.PORT``."""
    kind, _, name = column.partition(".")
    if kind not in _ROLES or not name:
        return column
    return f"s of {name}" if kind == "s" else name


def legend_title(kind: str, count: int, unit: str = "") -> str:
    """What the series of a legend are, and their unit: "boundary variable [A]", "sliding variables",
    "constraint residual"; "" for outputs (their entries name subsystem and port)."""
    if kind not in _ROLES:
        return ""
    return _ROLES[kind][count > 1] + (f" [{unit}]" if unit else "")


_TITLES = {"z": "boundary variables z", "s": "sliding variables s", "g": "constraint residuals g",
           "outputs": "outputs y of the subsystems"}


def panel_title(kind: str, quantity: str = "", unit: str = "", several: bool = False) -> str:
    """The title of a panel of ``kind`` (z, s, g or outputs); ``several``: the plot has a panel per unit (or
    output name), and the title says which: "(unit: A)", never "in A", which reads as a subsystem's name."""
    if not several:
        return _TITLES[kind]
    return _TITLES[kind] + (f" (unit: {unit})" if unit else f": {quantity}")


def log_panel_notes(kind: str, t: np.ndarray, values: np.ndarray) -> tuple[str, str]:
    """(title, floor) of the log10 panel of ``values`` (columns of s or g over ``t``).

    The title says the level the series settle to: "late max", the max of |value| over the second half of
    the run (t >= t_last / 2, as late_max_abs_s and late_max_abs_g of summary.json), "round-off" when that is
    below 1e-13 times the largest |value| (at least 1), "exactly 0" when it is 0. ``floor`` labels the line
    at 1e-17 where exact zeros (which have no logarithm) and values below it are drawn, when there are any
    ("" otherwise).
    """
    mags = np.abs(values)
    finite = mags[np.isfinite(mags)]
    title = f"log10 |{kind}|"
    if t.size and finite.size:
        t_late = float(t[-1]) / 2.0
        late = mags[t >= t_late - 1e-12]
        late = late[np.isfinite(late)]
        if late.size:
            level = float(np.max(late))
            if level == 0.0:
                title += f": exactly 0 for t >= {t_late:g} s"
            else:
                title += f": late max {level:.1e} (t >= {t_late:g} s)" + (
                    ", round-off" if level < _ROUND_OFF * max(1.0, float(np.max(finite))) else "")
    zeros, tiny = bool(np.any(finite == 0.0)), bool(np.any((finite > 0.0) & (finite < _LOG_FLOOR)))
    what = "exact zeros and\nvalues below it" if zeros and tiny else \
        "exact zeros" if zeros else "values below it" if tiny else ""
    return title, f"drawn at 1e-17:\n{what}" if what else ""


def _series(ax: Axes, t: np.ndarray, values: np.ndarray, names: list[str], short: list[str]) -> str:
    """Draw the columns of ``values`` on ``ax``; with more than MAX_SERIES, their envelope and a few of them.

    Returns the note naming (by ``short``) the series that are only in the envelope ("" when all are drawn).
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
    rest = short[HEAD:n - TAIL]
    return f"and {len(rest)} more: {rest[0]} .. {rest[-1]}" if len(rest) > 1 else f"and {rest[0]}"


def _panel(ax: Axes, t: np.ndarray, values: np.ndarray, columns: list[str], title: str, ylabel: str,
           legend: str = "", floor: str = "", left_out: bool = True) -> None:
    """One panel: the series of the results.csv ``columns`` (named by :func:`series_label` in the legend, under
    the title ``legend``) and, when ``floor`` says what is drawn there, a dotted line at log10 of the floor;
    ``left_out``: name the series only in the envelope on the right of the title (the log10 panel of the same
    series leaves that to the panel above)."""
    names = [series_label(c) for c in columns]
    note = _series(ax, t, values, names, [c.partition(".")[2] if c[:2] in ("z.", "s.", "g.") else c
                                          for c in columns])
    if floor:
        ax.axhline(np.log10(_LOG_FLOOR), color="0.45", ls=":", lw=1.0, label=floor)
    ax.set_title(title, loc="left", fontsize=9)
    if note and left_out:
        ax.set_title(note, loc="right", fontsize=8, color="0.3")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if names:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0,
                  title=legend or None, title_fontsize=8, alignment="left")
    else:
        ax.text(0.5, 0.5, "no such columns in results.csv", ha="center", va="center", transform=ax.transAxes,
                color="0.4")


def _figure(run: RunData, kind: str) -> Figure:
    from matplotlib.figure import Figure

    panels = _groups(run, kind) or [(kind if kind != "outputs" else "y", "", [])]
    log = kind in ("s", "g")
    rows = len(panels) * (2 if log else 1)
    fig = Figure(figsize=(8.0, 1.0 + _PANEL_HEIGHT * rows), dpi=_DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    t = run.t
    several = len(panels) > 1
    for i, (quantity, unit, cols) in enumerate(panels):
        names = [run.header[c] for c in cols]
        values = run.data[:, cols]
        legend = legend_title(kind, len(cols), unit)
        _panel(axes[i], t, values, names, panel_title(kind, quantity, unit, several), _ylabel(quantity, unit),
               legend)
        if log:
            with np.errstate(divide="ignore", invalid="ignore"):
                logs = np.log10(np.maximum(np.abs(values), _LOG_FLOOR))
            title, floor = log_panel_notes(kind, t, values)
            _panel(axes[len(panels) + i], t, logs, names, title, f"log10 |{quantity}|" + (f" ({unit})" if unit else ""),
                   legend, floor, left_out=False)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{_TITLES[kind]} — {run.name}" + (f"\n{run.title}" if run.title else ""), fontsize=10)
    return fig


def _steps_figure(run: RunData) -> Figure:
    """The step size over time under error control (results.csv's ``dt`` column, each step at its end), the
    steps redone shorter marked where they were tried."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 1.0 + _PANEL_HEIGHT), dpi=_DPI, layout="constrained")
    ax = fig.subplots()
    dt = run.data[1:, run.header.index("dt")]
    ax.step(run.t[1:], dt, where="pre", lw=1.2, label="step kept (at its end)")
    if run.rejected:
        t, h = zip(*run.rejected)
        ax.plot(t, h, "x", color="tab:red", ms=5, label=f"redone shorter ({len(run.rejected)})")
    if dt.size and np.all(dt[np.isfinite(dt)] > 0):
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("step [s]")
    ax.set_title("macro step under error control", loc="left", fontsize=9)
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, borderaxespad=0.0)
    fig.suptitle(f"step size — {run.name}" + (f"\n{run.title}" if run.title else ""), fontsize=10)
    return fig


def build_figures(run_dir: Path) -> dict[str, Figure]:
    """The figures of a run directory, by file name (:data:`PLOT_FILES`, and :data:`STEP_PLOT` where the step
    varied), drawn but not saved."""
    run = load_run(run_dir)
    figures = {f"{kind}.png": _figure(run, kind) for kind in ("z", "s", "g", "outputs")}
    if "dt" in run.header:
        figures[STEP_PLOT] = _steps_figure(run)
    return figures


def save_figures(figures: Mapping[str, Figure], run_dir: Path) -> list[Path]:
    """Write ``figures`` (file name -> figure) into ``run_dir``; returns the files written."""
    written = []
    for name, fig in figures.items():
        path = run_dir / name
        fig.savefig(path, dpi=_DPI)
        written.append(path)
    return written


def plot_run(run_dir: Path) -> list[Path]:
    """Draw ``z.png``, ``s.png``, ``g.png`` and ``outputs.png`` from ``run_dir/results.csv`` (and ``dt.png``, the
    step size, where it varied).

    s and g get a second panel per unit with log10 |value|, which says the level they settle to.
    Returns the files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    return save_figures(build_figures(run_dir), run_dir)

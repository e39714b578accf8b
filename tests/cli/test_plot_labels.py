"""What the plots say in words: legends name the series and what they are (boundary variable, sliding
variable, constraint residual) with their unit, titles give a unit as "(unit: A)" (not "in A", which reads as
subsystem A), a junction's boundary variables have the unit of its ports, the log10 panels say the level s and
g settle to (round-off only when it is) and mark where exact zeros are drawn."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim_bus.config import load_system
from cosim_bus.plotting import build_figures, legend_title, log_panel_notes, panel_title, series_label
from cosim_bus.runtime.local import run_memory

ROOT = Path(__file__).resolve().parents[2]


def texts(fig) -> list[str]:
    """Every text of a figure: titles, axis labels, legend titles and entries."""
    out = [fig.get_suptitle()]
    for ax in fig.axes:
        out += [ax.get_title(loc="left"), ax.get_title(loc="right"), ax.get_ylabel(), ax.get_xlabel()]
        legend = ax.get_legend()
        if legend is not None:
            out += [legend.get_title().get_text(), *(t.get_text() for t in legend.get_texts())]
    return [t for t in out if t]


def legends(fig) -> list[tuple[str, list[str]]]:
    return [(ax.get_legend().get_title().get_text(), [t.get_text() for t in ax.get_legend().get_texts()])
            for ax in fig.axes]


def test_labels_say_what_a_series_is():
    assert [series_label(c) for c in ("z.z", "s.g", "g.g", "A.y", "z.node_b1", "s.node_sum")] == [
        "z", "s of g", "g", "A.y", "node_b1", "s of node_sum"]
    assert legend_title("z", 1, "N") == "boundary variable [N]"
    assert legend_title("z", 32, "A") == "boundary variables [A]"
    assert legend_title("s", 1) == "sliding variable"
    assert legend_title("g", 2, "V") == "constraint residuals [V]"
    assert legend_title("outputs", 3, "A") == ""
    assert panel_title("outputs") == "outputs y of the subsystems"
    assert panel_title("outputs", "i", "A", several=True) == "outputs y of the subsystems (unit: A)"
    assert panel_title("outputs", "p", "", several=True) == "outputs y of the subsystems: p"
    assert panel_title("g", "g", "V", several=True) == "constraint residuals g (unit: V)"


def test_the_log_panel_says_the_level_and_where_zeros_are_drawn():
    t = np.linspace(0.0, 10.0, 101)
    settles = np.exp(-5.0 * t)[:, None] + 1e-6               # levels off at 1e-6: not round-off
    assert log_panel_notes("s", t, settles) == ("log10 |s|: late max 1.0e-06 (t >= 5 s)", "")
    tiny = np.where(t < 1.0, 1.0, 3e-16)[:, None]
    assert log_panel_notes("g", t, tiny)[0] == "log10 |g|: late max 3.0e-16 (t >= 5 s), round-off"
    # round-off is relative to the series' scale: 3e-10 is round-off of values near 1e6, not of values near 1
    assert log_panel_notes("g", t, tiny * 1e6)[0] == "log10 |g|: late max 3.0e-10 (t >= 5 s), round-off"
    level = np.where(t < 1.0, 1.0, 3e-10)[:, None]
    assert log_panel_notes("g", t, level)[0] == "log10 |g|: late max 3.0e-10 (t >= 5 s)"
    zeros = np.where(t < 1.0, 1.0, 0.0)[:, None]
    assert log_panel_notes("s", t, zeros) == ("log10 |s|: exactly 0 for t >= 5 s", "drawn at 1e-17:\nexact zeros")
    mixed = np.column_stack([zeros[:, 0], np.where(t < 1.0, 1.0, 1e-19)])
    assert log_panel_notes("s", t, mixed)[1] == "drawn at 1e-17:\nexact zeros and\nvalues below it"


def write_run(path: Path, columns: dict[str, np.ndarray], summary: dict) -> Path:
    path.mkdir()
    header = list(columns)
    rows = np.column_stack([columns[h] for h in header])
    lines = [",".join(header), *(",".join(repr(float(v)) for v in row) for row in rows)]
    (path / "results.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return path


def test_the_figures_use_the_words(tmp_path):
    t = np.linspace(0.0, 10.0, 101)
    s = np.where(t < 0.5, 0.9, 0.0) + 1e-6 * (t > 3)           # exact zeros, then a level of 1e-6
    run = write_run(tmp_path / "run", {"t": t, "z.z": np.cos(t), "s.g": s, "g.g": s / 2, "A.y": np.sin(t),
                                       "B.y": -np.sin(t)},
                    {"units": {"z.z": "N", "A.y": "m", "B.y": "m", "g.g": "m", "s.g": "m"}})
    figs = build_figures(run)
    assert legends(figs["z.png"]) == [("boundary variable [N]", ["z"])]
    assert legends(figs["s.png"]) == [("sliding variable [m]", ["s of g"]),
                                      ("sliding variable [m]", ["s of g", "drawn at 1e-17:\nexact zeros"])]
    assert legends(figs["g.png"])[0] == ("constraint residual [m]", ["g"])
    assert figs["s.png"].axes[1].get_title(loc="left") == "log10 |s|: late max 1.0e-06 (t >= 5 s)"
    every = [x for fig in figs.values() for x in texts(fig)]
    for cryptic in ("z.z", "s.g", "g.g", "round-off", " in m", " in N"):
        assert not any(cryptic in x for x in every), cryptic
    line = figs["s.png"].axes[1].get_lines()[-1]                 # the floor, where the zeros are drawn
    assert line.get_label().startswith("drawn at 1e-17") and set(line.get_ydata()) == {-17.0}


@pytest.fixture(scope="module")
def m4(tmp_path_factory) -> Path:
    """The 4-branch junction example (vector form: the boundary variables are the branch currents)."""
    out = tmp_path_factory.mktemp("m4")
    summary = run_memory(load_system(ROOT / "examples" / "scale" / "m4.toml", ["run.t_end=0.05"]), out)
    assert summary.status == "completed"
    return out


def test_a_junctions_boundary_variables_get_the_unit_of_its_ports(m4):
    units = json.loads((m4 / "summary.json").read_text(encoding="utf-8"))["units"]
    assert {k: units[k] for k in ("z.node_b1", "z.node_b4", "g.node_sum", "s.node_sum", "g.node_eq_b2",
                                  "s.node_eq_b2", "src.i", "b1.v")} == {
        "z.node_b1": "A", "z.node_b4": "A", "g.node_sum": "A", "s.node_sum": "A", "g.node_eq_b2": "V",
        "s.node_eq_b2": "V", "src.i": "A", "b1.v": "V"}
    figs = build_figures(m4)
    assert [ax.get_ylabel() for ax in figs["z.png"].axes] == ["z [A]"]
    assert legends(figs["z.png"]) == [("boundary variables [A]", ["node_b1", "node_b2", "node_b3", "node_b4"])]
    assert [ax.get_title(loc="left") for ax in figs["g.png"].axes[:2]] == [
        "constraint residuals g (unit: V)", "constraint residuals g (unit: A)"]


def test_a_common_effort_boundary_variable_gets_the_effort_unit_its_inputs_declare(tmp_path):
    # scalar form: the boundary variable is the node voltage, which no branch outputs: the branches' input v
    # is in V (services/electric.py, InductiveBranch.describe)
    summary = run_memory(load_system(ROOT / "examples" / "scale" / "m4_scalar.toml", ["run.t_end=0.05"]), tmp_path)
    assert summary.status == "completed"
    units = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))["units"]
    assert {k: v for k, v in units.items() if k.startswith("z.")} == {f"z.{b}": "V" for b in summary.final_z}

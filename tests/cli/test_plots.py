"""The plots of a run: labelled y-axes with units where known, one panel per unit (or output name), an
envelope and a short legend outside the axes when a panel has many series, and the same four files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection

from cosim_bus.plotting import HEAD, MAX_SERIES, PLOT_FILES, TAIL, build_figures, column_units, plot_run

ROOT = Path(__file__).resolve().parents[2]


def run_memory(system: Path, out: Path, *sets: str) -> Path:
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(system), "--transport", "memory",
                           "--no-plots", "--out", str(out), *(a for s in sets for a in ("--set", s))],
                          cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out


@pytest.fixture(scope="module")
def m32(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("m32")
    system = base / "m32.toml"
    subprocess.run([sys.executable, str(ROOT / "examples" / "scale" / "generate.py"), "32", "--form", "scalar",
                    "--t-end", "0.5", "--out", str(system)], check=True, capture_output=True, timeout=60)
    return run_memory(system, base / "run")


@pytest.fixture(scope="module")
def refrigeration(tmp_path_factory) -> Path:
    return run_memory(ROOT / "examples" / "refrigeration" / "branch.toml", tmp_path_factory.mktemp("refr") / "run",
                      "run.t_end=2")


def copy_run(src: Path, dst: Path, units: dict[str, str] | None) -> Path:
    """results.csv and summary.json of ``src`` in ``dst``, the summary's "units" replaced (None: none)."""
    dst.mkdir()
    (dst / "results.csv").write_bytes((src / "results.csv").read_bytes())
    summary = json.loads((src / "summary.json").read_text(encoding="utf-8"))
    summary.pop("units", None)
    if units is not None:
        summary["units"] = units
    (dst / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    return dst


def legend_labels(ax) -> list[str]:
    legend = ax.get_legend()
    return [] if legend is None else [t.get_text() for t in legend.get_texts()]


def test_many_series_give_an_envelope_a_short_legend_and_a_note(m32, tmp_path):
    figs = build_figures(copy_run(m32, tmp_path / "m32", None))
    assert set(figs) == set(PLOT_FILES)
    outputs = figs["outputs.png"].axes
    assert len(outputs) == 1                          # src.i and b1.i..b32.i: one quantity, i
    ax = outputs[0]
    labels = legend_labels(ax)
    assert len(labels) <= HEAD + TAIL + 1 < MAX_SERIES
    assert labels == ["min..max of all 33", "src.i", "b1.i", "b2.i", "b31.i", "b32.i"]
    assert any(isinstance(c, PolyCollection) for c in ax.collections)       # the shaded band
    assert len(ax.get_lines()) == HEAD + TAIL
    assert ax.get_title(loc="right") == "and 28 more: b3.i .. b30.i"
    assert ax.get_ylabel() == "i"


def test_the_legend_stays_outside_the_axes_and_leaves_them_their_height(m32):
    for name, fig in build_figures(m32).items():
        FigureCanvasAgg(fig).draw()
        fig_height = fig.bbox.height
        for ax in fig.axes:
            legend = ax.get_legend()
            assert legend is not None, name
            assert legend.get_window_extent().x0 >= ax.get_window_extent().x1, name
            assert ax.get_window_extent().height > 0.5 * fig_height / len(fig.axes), name
            assert ax.get_window_extent().width > 0.6 * fig.bbox.width, name


def test_every_axis_is_labelled(m32, refrigeration):
    for run in (m32, refrigeration):
        for name, fig in build_figures(run).items():
            for ax in fig.axes:
                assert ax.get_ylabel().strip(), (run, name)
            assert fig.axes[-1].get_xlabel() == "t [s]"
    s = build_figures(refrigeration)["s.png"].axes
    # s has the unit of its constraint: the run's summary gives it (bar for merge_eq_B, g/s for merge_sum)
    assert [ax.get_ylabel() for ax in s] == ["s [bar]", "s [g/s]", "log10 |s| (bar)", "log10 |s| (g/s)"]


def test_the_units_the_run_declares_reach_the_axes(m32, refrigeration):
    # the services declare i in A (electric), p in bar and mdot in g/s (refrigeration)
    assert [ax.get_ylabel() for ax in build_figures(m32)["outputs.png"].axes] == ["i [A]"]
    assert [ax.get_ylabel() for ax in build_figures(refrigeration)["outputs.png"].axes] == ["p [bar]", "mdot [g/s]"]


def test_outputs_without_units_get_a_panel_per_output_name(refrigeration, tmp_path):
    axes = build_figures(copy_run(refrigeration, tmp_path / "refr", None))["outputs.png"].axes
    assert [ax.get_ylabel() for ax in axes] == ["p", "mdot"]
    assert [legend_labels(ax) for ax in axes] == [["A.p", "B.p"], ["line.mdot"]]


def test_units_in_the_summary_label_the_axes_and_split_the_panels(refrigeration, tmp_path):
    run = copy_run(refrigeration, tmp_path / "refr", {
        "A.p": "bar", "B.p": "bar", "line.mdot": "g/s", "z.merge_A": "g/s", "z.merge_B": "g/s",
        "g.merge_eq_B": "bar", "g.merge_sum": "g/s"})
    figs = build_figures(run)
    outputs = figs["outputs.png"].axes
    assert [ax.get_ylabel() for ax in outputs] == ["p [bar]", "mdot [g/s]"]
    assert [legend_labels(ax) for ax in outputs] == [["A.p", "B.p"], ["line.mdot"]]
    assert [ax.get_ylabel() for ax in figs["z.png"].axes] == ["z [g/s]"]
    g = figs["g.png"].axes                       # a panel per unit, then log10 |g| per unit
    assert [ax.get_ylabel() for ax in g] == ["g [bar]", "g [g/s]", "log10 |g| (bar)", "log10 |g| (g/s)"]
    assert [legend_labels(ax) for ax in g[:2]] == [["merge_eq_B"], ["merge_sum"]]
    assert [ax.get_ylabel() for ax in figs["s.png"].axes] == ["s", "log10 |s|"]   # no unit given for s


def test_units_from_the_resolved_system():
    header = ["t", "z.z", "s.g", "g.g", "g.h", "A.y", "B.y", "remnant"]
    summary = {"config": {"boundary": [{"name": "z", "unit": "N"}],
                          "constraint": [{"name": "g", "outputs": {"A.y": 1.0, "B.y": 1.0}},
                                         {"name": "h", "outputs": {"A.y": 1.0}, "boundary": {"z": 1.0}}]},
               "units": {"A.y": "m", "B.y": "m"}}
    # h mixes m and N: no unit for it
    assert column_units(header, summary) == {"z.z": "N", "A.y": "m", "B.y": "m", "g.g": "m"}
    assert column_units(header, {}) == {}


def test_plot_run_writes_the_four_files(refrigeration):
    written = plot_run(refrigeration)
    assert [p.name for p in written] == list(PLOT_FILES)
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

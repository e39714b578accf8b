"""The table of examples/paper/README.md ("What cosim-bus observes") holds the numbers of the summary.json
files kept in examples/paper/plots/, and those are what the README's command prints now (memory transport,
exact z-queries), to the digits shown, round-off entries included."""

from __future__ import annotations

import json
import re
import subprocess
from dataclasses import fields

import pytest

from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import RunSummary

from ..conftest import PAPER, paper_system

COLUMNS = ("late_max_abs_g", "late_max_abs_s", "max_abs_s")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]  # "max\|g\|" is one cell


def table() -> dict[str, dict[str, str]]:
    lines = (PAPER / "README.md").read_text(encoding="utf-8").splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("| case | fct | z0 |"))
    names = _cells(lines[head])
    rows = {}
    for line in lines[head + 2:]:
        if not line.startswith("|"):
            break
        cells = dict(zip(names, _cells(line)))
        rows[cells["case"]] = cells
    return rows


ROWS = table()


def shown(cells: dict[str, str]) -> dict[str, float | bool]:
    return {"converged": cells["converged"].strip("*") == "yes", "late_max_abs_g": float(cells["late max\\|g\\|"]),
            "late_max_abs_s": float(cells["late max\\|s\\|"]), "max_abs_s": float(cells["max\\|s\\|"]),
            "z": float(cells["final z"])}


def test_the_table_has_every_case():
    assert set(ROWS) == {p.stem for p in PAPER.glob("fig*.toml")}


@pytest.mark.parametrize("case", sorted(ROWS))
def test_the_table_is_the_kept_summary_and_what_a_run_prints_now(case, tmp_path):
    want = shown(ROWS[case])
    kept = json.loads((PAPER / "plots" / case / "summary.json").read_text(encoding="utf-8"))
    now = run_memory(paper_system(case, "coordinator.zquery=exact"), tmp_path)
    for source, got in (("plots/" + case + "/summary.json", kept), ("a run now", now.__dict__)):
        assert got["status"] == "completed" and got["converged"] == want["converged"], source
        for key in COLUMNS:
            assert got[key] == pytest.approx(want[key], rel=6e-3), (source, key)  # 3 digits
        assert got["final_z"]["z"] == pytest.approx(want["z"], rel=1e-5, abs=1e-6), source


def test_the_kept_summaries_have_the_keys_a_run_writes_now():
    keys = [f.name for f in fields(RunSummary)]
    for case in sorted(ROWS):
        kept = json.loads((PAPER / "plots" / case / "summary.json").read_text(encoding="utf-8"))
        assert list(kept) == keys, f"plots/{case}/summary.json: run the README's command again and copy it"


def test_the_readmes_command_runs_every_case_into_a_folder_git_ignores():
    """Running the command that produced the table leaves `git status` as it was."""
    text = (PAPER / "README.md").read_text(encoding="utf-8")
    (block,) = [b for b in re.findall(r"```sh\n(.*?)```", text, flags=re.S) if "coordinator.zquery=exact" in b]
    loop = re.match(r"for case in ([\w ]+); do cosim run examples/paper/\$case\.toml", block)
    assert loop is not None and sorted(loop.group(1).split()) == sorted(ROWS)
    out = re.search(r"--out ([^\s;]+)", block)
    assert out is not None and out.group(1).endswith("/$case")
    root = str(PAPER.parents[1])
    if subprocess.run(["git", "-C", root, "rev-parse"], capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    written = [out.group(1).replace("$case", case) + "/results.csv" for case in sorted(ROWS)]
    proc = subprocess.run(["git", "-C", root, "check-ignore", "--no-index", *written], capture_output=True, text=True)
    assert proc.stdout.split() == written  # every one of them ignored

"""Loading the examples' accuracy scripts (examples/ is not a package) without leaving bytecode."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from ..conftest import load_script

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load_example(name: str) -> ModuleType:
    return load_script(EXAMPLES / name / "accuracy.py", f"example_{name}_accuracy")


def _cells(line: str) -> list[float]:
    return [float(c) for c in line.strip().strip("|").split("|") if c.strip()]


def check_published(rows, markdown, name: str, keys) -> None:
    """The committed accuracy.json holds the numbers of ``rows`` just recomputed (matched by form and dt),
    and the README's tables are ``markdown`` of the committed json (to the digits shown): a change of the
    method or of a model that moves them fails here."""
    import json

    import pytest

    committed = json.loads((EXAMPLES / name / "accuracy.json").read_text(encoding="utf-8"))
    for got in rows:
        kept = next(r for r in committed["rows"] if r["dt"] == got["dt"] and r.get("form") == got.get("form"))
        for key in keys(got):
            assert got[key] == pytest.approx(kept[key], rel=1e-4), (got.get("form"), got["dt"], key)
    readme = (EXAMPLES / name / "README.md").read_text(encoding="utf-8")
    assert f"python examples/{name}/accuracy.py" in readme
    for heading in (ln for ln in markdown(committed).splitlines() if ln.startswith("**")):
        assert "{" not in heading and heading in readme, heading  # e.g. the constraints, named in words
    want = [ln for ln in markdown(committed).splitlines() if ln.startswith("| 0.")]
    have = [ln for ln in readme.splitlines() if ln.startswith("| 0.")]
    assert len(have) == len(want), "the README's accuracy tables do not match accuracy.json"
    for w, h in zip(want, have):
        assert _cells(h) == pytest.approx(_cells(w), rel=2e-2), (w, h)

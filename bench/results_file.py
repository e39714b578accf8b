"""Where a benchmark puts what it measured: its numbers as JSON and its table in bench/README.md, between the
markers of its section (the section added at the end the first time)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent


def write(name: str, marker: str, heading: str, results: dict[str, Any], table: str) -> None:
    """``bench/<name>.json`` and the ``<!-- <marker>:begin -->`` ... ``end`` section of bench/README.md."""
    (HERE / f"{name}.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    readme = HERE / "README.md"
    text = readme.read_text(encoding="utf-8")
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    if begin in text:
        text = text[:text.index(begin) + len(begin)] + "\n" + table + "\n" + text[text.index(end):]
    else:
        text += f"\n## {heading}\n\n{begin}\n{table}\n{end}\n"
    readme.write_text(text, encoding="utf-8")

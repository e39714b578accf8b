"""JSON Schema of every wire message and of the system file, generated from the pydantic models.

``schemas/`` at the top of the repository holds the generated files; a test fails when they drift from
the models. Regenerate them with::

    python -m cosim_bus.schemas            # write schemas/*.schema.json
    python -m cosim_bus.schemas --check    # exit 1, listing the files that differ, if any

The messages travel as msgpack, not JSON; the schemas describe the same maps (field names, types,
bounds), so a subsystem written in another language can be checked against them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from .config import SystemConfig
from .protocol.messages import (
    BatchReply,
    BatchRequest,
    Checkpoint,
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    RestoreReply,
    RestoreRequest,
    RunRows,
    RunStatus,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
)

__all__ = ["SCHEMA_DIR", "MESSAGES", "generate", "render", "write_schemas", "check_schemas", "main"]

#: Where the generated files are kept: ``schemas/`` next to the package.
SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"

#: File name (without ``.schema.json``) of each wire message, in the order of an exchange.
MESSAGES: dict[str, type[BaseModel]] = {
    "describe_request": DescribeRequest,
    "describe_reply": DescribeReply,
    "step_request": StepRequest,
    "step_reply": StepReply,
    "top_request": TopRequest,
    "top_reply": TopReply,
    "restore_request": RestoreRequest,
    "restore_reply": RestoreReply,
    "error_reply": ErrorReply,
    "batch_request": BatchRequest,
    "batch_reply": BatchReply,
    "run_status": RunStatus,
    "run_rows": RunRows,
    "checkpoint": Checkpoint,
}

_SUFFIX = ".schema.json"


def generate() -> dict[str, dict[str, Any]]:
    """``{file name: JSON Schema}`` for every wire message and for the system file (``system``)."""
    schemas = {f"{name}{_SUFFIX}": model.model_json_schema() for name, model in MESSAGES.items()}
    schemas[f"system{_SUFFIX}"] = SystemConfig.model_json_schema(by_alias=True)
    return schemas


def render(schema: dict[str, Any]) -> str:
    """The text of a schema file: sorted keys, 2-space indent, a trailing newline."""
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_schemas(directory: Path = SCHEMA_DIR) -> list[Path]:
    """Write every schema to ``directory`` (created if needed), removing schema files no model makes.

    Returns the paths written.
    """
    directory.mkdir(parents=True, exist_ok=True)
    schemas = generate()
    for path in directory.glob(f"*{_SUFFIX}"):
        if path.name not in schemas:
            path.unlink()
    paths = []
    for name, schema in schemas.items():
        path = directory / name
        path.write_text(render(schema), encoding="utf-8")
        paths.append(path)
    return paths


def check_schemas(directory: Path = SCHEMA_DIR) -> list[str]:
    """Names of the files in ``directory`` that are missing, differ from the models, or are left over."""
    expected = {name: render(schema) for name, schema in generate().items()}
    drifted = []
    for name, text in expected.items():
        path = directory / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            drifted.append(name)
    stale = sorted(p.name for p in directory.glob(f"*{_SUFFIX}") if p.name not in expected)
    return drifted + stale


def main(directory: Path = SCHEMA_DIR, check: bool = False) -> int:
    """Write the schemas, or with ``check`` report drift; returns the exit code."""
    if check:
        drifted = check_schemas(directory)
        if drifted:
            print(f"schemas in {directory} differ from the models; run `python -m cosim_bus.schemas`:",
                  file=sys.stderr)
            for name in drifted:
                print(f"  {name}", file=sys.stderr)
            return 1
        print(f"schemas in {directory} are up to date")
        return 0
    for path in write_schemas(directory):
        print(f"wrote {path}")
    return 0


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m cosim_bus.schemas", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if any file has drifted")
    parser.add_argument("--dir", type=Path, default=SCHEMA_DIR,
                        help=f"where the files are (default {SCHEMA_DIR})")
    return parser.parse_args(argv)


if __name__ == "__main__":
    args = _parse(None)
    sys.exit(main(args.dir, args.check))

"""The JSON Schemas in ``schemas/`` are what the models generate, and they describe real data.

"Real data" is the example system files of ``examples/paper`` and the maps that travel on the wire; both
are checked structurally (known keys, required keys, JSON types) against the committed schema files by a
small walker, and the system files also against the pydantic model itself.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import msgpack
import pytest

from cosim_bus import schemas
from cosim_bus.config import SystemConfig, load_system
from cosim_bus.protocol import encode

from ..conftest import PAPER, ROOT
from .test_codec import SAMPLES

SCHEMA_DIR = ROOT / "schemas"
EXAMPLES = sorted(PAPER.glob("*.toml"))
REGENERATE = "run `python -m cosim_bus.schemas` and commit schemas/"


def _committed(name: str) -> dict[str, Any]:
    return json.loads((SCHEMA_DIR / name).read_text(encoding="utf-8"))


# -- a structural walker over a JSON Schema (the subset pydantic emits) -------------------------------
_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def conform(value: Any, schema: dict[str, Any], root: dict[str, Any], where: str = "") -> list[str]:
    """Problems of ``value`` against ``schema``: unknown and missing keys, wrong JSON types, consts, enums."""
    if "$ref" in schema:
        node: Any = root
        for part in schema["$ref"].removeprefix("#/").split("/"):
            node = node[part]
        return conform(value, node, root, where)
    label = where or "(top level)"
    if "anyOf" in schema:
        options = [conform(value, option, root, where) for option in schema["anyOf"]]
        if any(not o for o in options):
            return []

        def wrong_shape(problems: list[str]) -> bool:
            return len(problems) == 1 and problems[0].startswith(f"{label}: expected")

        # report the option of the shape that was written (a table for a table), then the closest
        return min(options, key=lambda o: (wrong_shape(o), len(o)))
    if "const" in schema and value != schema["const"]:
        return [f"{label}: expected {schema['const']!r}, got {value!r}"]
    if "enum" in schema and value not in schema["enum"]:
        return [f"{label}: expected one of {schema['enum']}, got {value!r}"]
    kind = schema.get("type")
    if kind == "number":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif kind == "integer":
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind == "string" and schema.get("format") == "binary":
        ok = isinstance(value, bytes)  # msgpack bin: what JSON Schema spells a binary string
    else:
        ok = kind not in _TYPES or isinstance(value, _TYPES[kind])
    if not ok:
        return [f"{label}: expected {kind}, got {type(value).__name__}"]
    problems = []
    if kind == "object":
        properties = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        problems += [f"{where}.{key}: required, but missing" for key in schema.get("required", [])
                     if key not in value]
        for key, item in value.items():
            if key in properties:
                problems += conform(item, properties[key], root, f"{where}.{key}")
            elif extra is False:
                problems.append(f"{where}.{key}: unknown key")
            elif isinstance(extra, dict):
                problems += conform(item, extra, root, f"{where}.{key}")
    elif kind == "array" and "items" in schema:
        for i, item in enumerate(value):
            problems += conform(item, schema["items"], root, f"{where}[{i}]")
    return problems


# -- drift ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(schemas.generate()))
def test_committed_schema_matches_the_models(name):
    path = SCHEMA_DIR / name
    assert path.is_file(), f"schemas/{name} is missing: {REGENERATE}"
    expected = schemas.render(schemas.generate()[name])
    assert path.read_text(encoding="utf-8") == expected, (
        f"schemas/{name} differs from what the models generate: {REGENERATE}")


def test_no_stale_schema_files():
    stale = sorted(p.name for p in SCHEMA_DIR.glob("*.schema.json") if p.name not in schemas.generate())
    assert not stale, f"schemas/ holds files no model generates ({', '.join(stale)}): {REGENERATE}"


def test_one_file_per_wire_message_and_one_for_the_system_file():
    names = set(schemas.generate())
    assert names == {"describe_request.schema.json", "describe_reply.schema.json", "step_request.schema.json",
                     "step_reply.schema.json", "top_request.schema.json", "top_reply.schema.json",
                     "restore_request.schema.json", "restore_reply.schema.json",
                     "error_reply.schema.json", "batch_request.schema.json", "batch_reply.schema.json",
                     "run_status.schema.json", "run_rows.schema.json", "checkpoint.schema.json",
                     "system.schema.json"}
    assert (SCHEMA_DIR / "README.md").is_file()


@pytest.mark.parametrize("name", sorted(schemas.generate()))
def test_files_are_pretty_sorted_json(name):
    text = (SCHEMA_DIR / name).read_text(encoding="utf-8")
    assert text.endswith("}\n") and not text.endswith("\n\n")
    assert text == json.dumps(json.loads(text), indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    assert text.startswith('{\n  "')


def test_check_reports_drifted_missing_and_stale_files(tmp_path, capsys):
    assert schemas.main(tmp_path) == 0
    assert schemas.check_schemas(tmp_path) == []
    assert schemas.main(tmp_path, check=True) == 0
    # drift one, delete one, leave a stale one
    step = tmp_path / "step_request.schema.json"
    schema = json.loads(step.read_text(encoding="utf-8"))
    schema["properties"]["dt"]["exclusiveMinimum"] = -1
    step.write_text(schemas.render(schema), encoding="utf-8")
    (tmp_path / "top_reply.schema.json").unlink()
    (tmp_path / "restart_request.schema.json").write_text("{}\n", encoding="utf-8")
    assert schemas.check_schemas(tmp_path) == ["step_request.schema.json", "top_reply.schema.json",
                                               "restart_request.schema.json"]
    capsys.readouterr()
    assert schemas.main(tmp_path, check=True) == 1
    err = capsys.readouterr().err
    assert "python -m cosim_bus.schemas" in err
    for name in ("step_request.schema.json", "top_reply.schema.json", "restart_request.schema.json"):
        assert name in err
    # regenerating repairs all three
    schemas.main(tmp_path)
    assert schemas.check_schemas(tmp_path) == []
    assert not (tmp_path / "restart_request.schema.json").exists()


def test_the_command_line(tmp_path):
    command = [sys.executable, "-m", "cosim_bus.schemas", "--check"]
    ok = subprocess.run(command, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    (tmp_path / "s").mkdir()
    drifted = subprocess.run([*command, "--dir", str(tmp_path / "s")], capture_output=True, text=True,
                             timeout=60)
    assert drifted.returncode == 1
    assert "system.schema.json" in drifted.stderr and "python -m cosim_bus.schemas" in drifted.stderr


# -- the schemas describe real data -------------------------------------------------------------------
def test_the_examples_exist():
    assert len(EXAMPLES) >= 5


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_system_files_conform(path: Path):
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    schema = _committed("system.schema.json")
    assert conform(raw, schema, schema) == []
    SystemConfig.model_validate(raw)  # the model itself: keys known, values valid
    load_system(path)  # and the cross-table checks


def test_an_unknown_key_does_not_conform():
    """The walker can fail: a misspelt key in a table, and in an input link."""
    raw = tomllib.loads(EXAMPLES[0].read_text(encoding="utf-8"))
    raw["coordinator"]["epsilon"] = 1.0
    raw["subsystem"][0]["inputs"]["u"] = {"from": "z", "gian": 2.0}
    del raw["run"]["dt"]
    schema = _committed("system.schema.json")
    problems = conform(raw, schema, schema)
    assert ".coordinator.epsilon: unknown key" in problems
    assert ".run.dt: required, but missing" in problems
    assert any("gian" in p for p in problems)


@pytest.mark.parametrize("sample", SAMPLES)
def test_wire_maps_conform_to_their_message_schema(sample):
    message = SAMPLES[sample]
    wire = msgpack.unpackb(encode(message), raw=False)
    name = {"describe": "describe_request", "description": "describe_reply", "step": "step_request",
            "stepped": "step_reply", "top": "top_request", "top_values": "top_reply",
            "restore": "restore_request", "restored": "restore_reply", "error": "error_reply",
            "batch": "batch_request", "batch_replies": "batch_reply", "run_status": "run_status",
            "run_rows": "run_rows", "checkpoint": "checkpoint"}[message.kind]
    schema = _committed(f"{name}.schema.json")
    assert conform(wire, schema, schema) == []
    # every field the model has is in the schema, and no other
    assert set(schema["properties"]) == set(type(message).model_fields)
    assert schema["additionalProperties"] is False
    # a map of another kind does not conform
    assert conform(dict(wire, kind="other"), schema, schema) != []

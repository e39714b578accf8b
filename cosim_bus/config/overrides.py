"""``--set TABLE.KEY=VALUE`` overrides, applied to the parsed file before it is validated.

Entries of the array tables are chosen by their whole name (never by a prefix: ``subsystem.A`` is not
``subsystem.AB``), the bonds of a junction by their subsystem; ``null`` removes a key so that its default
applies.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from typing import Any

from ..errors import ConfigError
from .reading import loads
from .schema import ARRAY_TABLES

__all__ = ["apply_overrides"]


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str]) -> list[str]:
    """Apply ``TABLE.KEY=VALUE`` strings to ``raw`` in place; return the problems found."""
    problems = []
    for item in overrides:
        key, sep, text = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(parts) or len(parts) < 2:
            problems.append(f"--set {item!r}: expected TABLE.KEY=VALUE, e.g. --set run.t_end=100")
            continue
        unset = text.strip() == "null"  # the bare word null removes the key, so that its default applies
        try:
            value = loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # a bare word is a string: --set subsystem.A.parameters.fct=atan
        except ConfigError as exc:
            problems += [f"--set {key.strip()}: {p}" for p in exc.problems]
            continue
        node: Any = raw
        for i, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                # entries by name; the bonds of a junction by their subsystem
                match = [e for e in node if isinstance(e, dict) and e.get("name", e.get("subsystem")) == part]
                if not match and part.isdigit() and int(part) < len(node):
                    match = [node[int(part)]]
                if not match:
                    names = ", ".join(str(e.get("name", e.get("subsystem"))) for e in node if isinstance(e, dict))
                    problems.append(f"--set {key}: no [[{parts[i - 1]}]] named {part!r} (have: {names})")
                    break
                node = match[0]
            elif isinstance(node, dict):
                if part not in node:
                    if part in ARRAY_TABLES and i == 0:
                        problems.append(f"--set {key}: the file has no [[{part}]] entries")
                        break
                    node[part] = {}
                node = node[part]
            else:
                problems.append(f"--set {key}: {'.'.join(parts[:i])} is a value, not a table")
                break
        else:
            old = node.get(parts[-1]) if isinstance(node, dict) else None
            if isinstance(node, list) or not isinstance(node, dict):
                problems.append(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
            elif unset:
                node.pop(parts[-1], None)
            elif isinstance(old, list) and not isinstance(value, list):
                example = "[" + ", ".join(repr(v) if not isinstance(v, float) else f"{v:g}" for v in old[:3]) + \
                    (", ..." if len(old) > 3 else "") + "]"
                problems.append(f"--set {key}: {key} is an array of {len(old)}; give the whole array, e.g. "
                                f"--set {key}={example}")
            elif isinstance(old, dict) and not isinstance(value, dict) and not _is_input(parts):
                problems.append(f"--set {key}: {key} is a table; set one of its keys instead")
            else:
                node[parts[-1]] = value
    return problems


def _is_input(parts: list[str]) -> bool:
    """Whether the key is an input of a subsystem (``subsystem.B.inputs.F``): its source may be a name or a
    table, so a name may replace a table (``{ from = [...], gain = ... }``) and a table a name."""
    return len(parts) == 4 and parts[0] == "subsystem" and parts[2] == "inputs"

"""Every problem at once, in the user's words: pydantic's errors turned into lines naming the field as the file
writes it, and the cross-table checks run on what is valid of a file that failed validation.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any, TypeGuard, cast

from pydantic import BaseModel, ValidationError

from .checks import cross_check
from .schema import ARRAY_TABLES, TABLES, InputLink, SystemConfig
from .values import CUT

__all__ = ["explain", "cross_check_salvaged"]


#: Models an entry can be validated as; pydantic names the member of a union in an error's location.
_MODELS: dict[str, type[BaseModel]] = {m.__name__: m for m in (*TABLES.values(), cast(type[BaseModel], InputLink))}


def _union_member(part: Any, node: Any) -> TypeGuard[str]:
    """Whether ``part`` of an error location is a union member pydantic inserted ("str", "InputLink")."""
    if not isinstance(part, str) or (isinstance(node, dict) and part in node):
        return False
    return part in _MODELS or part in {"str", "int", "float", "bool"} or part.startswith(("list[", "dict[", "literal["))


def _fits(member: str, value: Any) -> bool:
    """Whether the user wrote ``value`` in the shape of the union member (a table, an array, a value)."""
    if member in _MODELS or member.startswith("dict["):
        return isinstance(value, dict)
    if member.startswith("list["):
        return isinstance(value, list)
    if member.startswith("literal["):  # a word such as "consistent" in place of a number
        return isinstance(value, str)
    return not isinstance(value, dict | list)


def _short(text: str, limit: int = 80) -> str:
    """``text``, or its start and end around "...", when longer than ``limit``."""
    return text if len(text) <= limit else f"{text[:limit // 2 - 2]} ... {text[-(limit // 2 - 3):]}"


def explain(exc: ValidationError, raw: dict[str, Any]) -> list[str]:
    """Turn pydantic's errors into lines that name the field as the user wrote it.

    Where a value may take several shapes (``u = "z"`` or ``u = { from = ... }``), only the errors of the
    shape the user wrote are kept.
    """
    entries: list[tuple[str, list[tuple[str, bool]]]] = []
    for err in exc.errors():
        if err.get("input") is CUT and err["type"] != "extra_forbidden":
            continue  # a value already reported (too deep, too many values)
        loc = list(err["loc"])
        words: list[str] = []
        model: type[BaseModel] = SystemConfig  # the table the last key belongs to
        unions: list[tuple[str, bool]] = []  # (where, does this member fit what the user wrote)
        node: Any = raw
        for i, part in enumerate(loc):
            if isinstance(part, int) and isinstance(node, list):
                entry = node[part] if part < len(node) else {}
                name = entry.get("name", entry.get("subsystem")) if isinstance(entry, dict) else None
                words.append(str(name) if isinstance(name, str) else f"#{part + 1}")
                node = entry
                continue
            if _union_member(part, node):
                unions.append((".".join(words), _fits(part, node)))
                model = _MODELS.get(part, model)
                continue
            if (i == 0 or part == "bond") and i < len(loc) - 1:
                model = TABLES.get(str(part), model)
            words.append(str(part))
            node = node.get(part) if isinstance(node, dict) else None
        where = ".".join(words) or "(top level)"
        kind = err["type"]
        if kind == "extra_forbidden":
            allowed = ", ".join(f.alias or n for n, f in model.model_fields.items())
            line = f"{where}: unknown key; allowed here: {allowed}"
        elif kind == "missing":
            line = f"{where}: required, but missing"
        else:
            got = err.get("input")
            shown = "" if isinstance(got, dict | list) else f" (got {_short(repr(got))})"
            msg = err["msg"]  # lower-case only its first letter: it may quote a pattern
            if kind == "literal_error" and unions:  # a number or a word (initial = "consistent"): say both
                msg = f"expected a number or {err.get('ctx', {}).get('expected', msg)}"
            line = f"{where}: {msg[:1].lower()}{msg[1:]}{shown}"
        entries.append((line, unions))
    fitting = {where for _, unions in entries for where, fits in unions if fits}
    lines: list[str] = []
    # the errors of a shape the user did not write, where another shape fits, are dropped
    kept = [line for line, unions in entries if not any(not fits and where in fitting for where, fits in unions)]
    either = {line.split(": expected a number or ")[0] for line in kept if ": expected a number or " in line}
    for line in kept:
        if line.split(": ")[0] in either and ": expected a number or " not in line:
            continue  # said with the word it may also be
        if line not in lines:
            lines.append(line)
    return lines

_DROP = object()
#: Stand-in for a [run] table with errors, so that the other tables can still be cross-checked.
_RUN_STANDIN = {"dt": 1.0, "t_end": 1.0}
#: How cross-check problems name a missing entry of an array table (one taken out while salvaging).
_MISSING = {"subsystem": "no subsystem named", "boundary": "no boundary variable named"}


def cross_check_salvaged(raw: dict[str, Any]) -> list[str]:
    """:func:`cross_check` on the valid part of a file that failed validation.

    The values with errors are taken out (a whole entry of an array table when its name or a required
    key is wrong; the [run] table is replaced by a stand-in) and the cross-table problems that involve
    what was taken out are not reported: they would repeat, or follow from, the errors already listed.
    """
    data = copy.deepcopy(raw)
    touched: list[str] = []  # field paths as problems name them: "run", "subsystem.A.inputs.u"
    lost: set[str] = set()  # array tables that lost an entry
    config: SystemConfig | None = None
    for _ in range(8):  # each round takes out what has errors; a few rounds settle any file
        try:
            config = SystemConfig.model_validate(data)
            break
        except ValidationError as exc:
            if not _take_out(data, exc, touched, lost):
                return []
    if config is None:
        return []
    out = []
    for line in cross_check(config):
        where = line.split(":", 1)[0]
        if any(where == t or where.startswith(t + ".") for t in touched):
            continue
        if lost & {"boundary", "constraint", "junction"} and line.startswith(("there are ", "no [[boundary]]")):
            continue
        if any(_MISSING[t] in line for t in lost if t in _MISSING):
            continue
        out.append(line)
    return out


def _data_path(data: dict[str, Any], loc: Sequence[Any]) -> list[Any]:
    """The part of a pydantic error location that exists in ``data`` (union members skipped)."""
    path: list[Any] = []
    node: Any = data
    for part in loc:
        if (isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)) or (
                isinstance(node, dict) and part in node):
            path.append(part)
            node = node[part]
        elif not _union_member(part, node):
            break  # a missing key: what holds it is taken out
    return path


def _take_out(data: dict[str, Any], exc: ValidationError, touched: list[str], lost: set[str]) -> bool:
    """Take the values with errors out of ``data``; False when there is nothing left to check."""
    marks: list[list[Any]] = []
    for err in exc.errors():
        path = _data_path(data, err["loc"])
        if not path:
            return False  # the file as a whole is wrong
        if path[0] in ARRAY_TABLES:
            if len(path) == 1:
                return False  # e.g. no [[subsystem]] at all
            if len(path) == 2 or path[2] == "name":
                path = path[:2]  # a wrong entry or a wrong name: the whole entry
        marks.append(path if path[0] != "run" else ["run"])
    changed = False
    for path in marks:
        if path == ["run"]:
            if "run" not in touched:
                data["run"], changed = dict(_RUN_STANDIN), True
                touched.append("run")
            continue
        words, node, parent = [], data, None
        for part in path:
            if isinstance(node, list):
                entry = node[part]
                name = entry.get("name") if isinstance(entry, dict) else None
                words.append(name if isinstance(name, str) else f"#{part + 1}")
            else:
                words.append(str(part))
            parent, node = node, node[part]
            if node is _DROP:
                break
        if node is _DROP or parent is None:
            continue  # already taken out with what holds it
        parent[path[-1]] = _DROP
        changed = True
        touched.append(".".join(words))
        if path[0] in ARRAY_TABLES and len(path) == 2:
            lost.add(str(path[0]))
    _purge(data)
    return changed


def _purge(node: Any) -> None:
    """Remove the values marked ``_DROP`` (dict keys and list entries)."""
    if isinstance(node, dict):
        for k in [k for k, v in node.items() if v is _DROP]:
            del node[k]
        for v in node.values():
            _purge(v)
    elif isinstance(node, list):
        node[:] = [v for v in node if v is not _DROP]
        for v in node:
            _purge(v)

"""Values no table can hold, and parameters that cannot be sent to a subsystem: each is listed, naming its
place, and taken out of the parsed file before validation (so that the validation says nothing more of it).
"""

from __future__ import annotations

import datetime
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

from ..protocol.codec import MAX_MESSAGE_BYTES
from .reading import TooDeep
from .schema import MAX_DEPTH, MAX_PARAMETER_VALUES

__all__ = ["check_values", "CUT"]


class _Cut:
    """Stands in for a value already reported (too deep, too many values): nothing more is said about it."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<reported>"

    def __copy__(self) -> _Cut:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> _Cut:
        return self


CUT = _Cut()

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _unsendable(value: Any) -> str | None:
    """Why a scalar cannot be a parameter (JSON- and msgpack-clean, finite), or None."""
    if value is None or isinstance(value, bool | str):
        return None
    if isinstance(value, int):
        return None if -2**63 <= value < 2**63 else f"{value} is outside the 64-bit integer range"
    if isinstance(value, float):
        return None if math.isfinite(value) else f"{value!r} is not a finite number"
    if isinstance(value, datetime.date | datetime.time):
        kind = ("date-time" if isinstance(value, datetime.datetime) else
                "date" if isinstance(value, datetime.date) else "time")
        return f"{value.isoformat()} is a TOML {kind}, which cannot be sent to a subsystem; write it as a " \
               f'string, "{value.isoformat()}"'
    return f"a value of type {type(value).__name__} cannot be sent to a subsystem (strings, booleans, " \
           "integers, finite numbers, and arrays and tables of these)"


def _key(key: Any) -> str:
    """A key as a dotted path shows it: quoted unless it is a bare TOML key."""
    text = str(key)
    return text if _BARE_KEY.match(text) else '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _trail(trail: Sequence[Any]) -> str:
    """``[0][1].a``: the place inside a value, from its indices and keys."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{_key(p)}" for p in trail)


_NESTED = (dict, list, tuple, TooDeep)


def _shape(value: Any) -> tuple[int, int]:
    """How many levels of arrays and tables ``value`` nests, and how many scalars it holds.

    Iterative: a value may be thousands of levels deep, or hold millions of values.
    """
    if isinstance(value, TooDeep):
        return value.depth, 0
    if not isinstance(value, dict | list | tuple):
        return 0, 1
    depth = count = 0
    stack: list[tuple[Any, int]] = [(value, 1)]
    while stack:
        node, d = stack.pop()
        depth = max(depth, d)
        children = list(node.values()) if isinstance(node, dict) else node
        nested = [v for v in children if isinstance(v, _NESTED)]
        count += len(children) - len(nested)
        for v in nested:
            if isinstance(v, TooDeep):
                depth = max(depth, d + v.depth)
            else:
                stack.append((v, d + 1))
    return depth, count


def _unsendable_in(value: Any, keep: int = 3) -> tuple[list[tuple[tuple[Any, ...], str]], int]:
    """The place and the reason of the first ``keep`` scalars of ``value`` that cannot be sent, in the
    order of the file, and how many there are in all. Iterative, on a value :func:`_shape` bounded."""
    bad: list[tuple[tuple[Any, ...], str]] = []
    n_bad = 0

    def note(trail: tuple[Any, ...], why: str) -> None:
        nonlocal n_bad
        n_bad += 1
        if len(bad) < keep:
            bad.append((trail, why))

    def enter(node: Any, trail: tuple[Any, ...]) -> Iterator[tuple[Any, Any]]:
        if isinstance(node, dict):
            for k in node:
                if not isinstance(k, str):
                    note(trail, f"key {k!r} is not a string")
            return iter(node.items())
        return enumerate(node)

    if not isinstance(value, dict | list | tuple):
        if (why := _unsendable(value)) is not None:
            note((), why)
        return bad, n_bad
    stack: list[tuple[Iterator[tuple[Any, Any]], tuple[Any, ...]]] = [(enter(value, ()), ())]
    while stack:
        items, trail = stack[-1]
        for k, v in items:
            if isinstance(v, dict | list | tuple):
                stack.append((enter(v, (*trail, k)), (*trail, k)))
                break
            if (why := _unsendable(v)) is not None:
                note((*trail, k), why)
        else:
            stack.pop()
    return bad, n_bad


def _entry_word(entry: Any, index: int) -> str:
    """How a problem names an entry of an array table: by its name, else by its position."""
    name = entry.get("name", entry.get("subsystem")) if isinstance(entry, dict) else None
    return name if isinstance(name, str) else f"#{index + 1}"


def check_values(raw: dict[str, Any]) -> list[str]:
    """Values no table can hold, and parameters that cannot be sent; each is listed and taken out of ``raw``
    (replaced by a stand-in the validation says nothing more about).

    Every value nests at most :data:`MAX_DEPTH` levels; a subsystem's parameters hold only finite,
    msgpack-clean values, at most :data:`MAX_PARAMETER_VALUES` of them, and fit in one message.
    """
    problems: list[str] = []
    if not isinstance(raw, dict):
        return problems

    def walk(node: dict[str, Any] | list[Any], words: list[str], subsystem: bool) -> None:
        # the keys are str in a table, int in an array: Any, for mypy cannot tie them to node's type
        items: Iterable[tuple[Any, Any]] = node.items() if isinstance(node, dict) else enumerate(node)
        for key, value in list(items):
            word = _entry_word(value, key) if isinstance(key, int) else _key(key)
            here = [*words, word]
            if subsystem and key == "parameters" and isinstance(value, dict):
                if not _parameters_ok(".".join(here), value):
                    node[key] = CUT
                continue
            tables = isinstance(value, dict) or (isinstance(value, list) and value and
                                                 all(isinstance(e, dict) for e in value))
            if tables and len(here) < 6:  # the file's own tables: descend, to name the key
                walk(value, here, subsystem=len(here) == 2 and here[0] == "subsystem")
                continue
            depth, _ = _shape(value)
            if depth > MAX_DEPTH:
                problems.append(f"{'.'.join(here)}: nested {depth:,} levels deep; at most {MAX_DEPTH} are "
                                "accepted")
                node[key] = CUT

    def _parameters_ok(where: str, params: dict[str, Any]) -> bool:
        """Check one subsystem's parameters; False when they are to be taken out as a whole."""
        total, clean = 0, True
        for name in list(params):
            field = f"{where}.{_key(name)}"
            depth, count = _shape(params[name])
            if depth > MAX_DEPTH:
                problems.append(f"{field}: nested {depth:,} levels deep; at most {MAX_DEPTH} are accepted")
                params[name], clean = CUT, False
            elif count > MAX_PARAMETER_VALUES:
                problems.append(f"{field}: {count:,} values; at most {MAX_PARAMETER_VALUES:,} are accepted")
                params[name], clean = CUT, False
            else:
                total += count
                bad, n_bad = _unsendable_in(params[name])
                problems.extend(f"{field}{_trail(trail)}: {why}" for trail, why in bad)
                if n_bad > len(bad):
                    problems.append(f"{field}: {n_bad - len(bad):,} more values like these")
                clean = clean and not n_bad
        if total > MAX_PARAMETER_VALUES:
            problems.append(f"{where}: {total:,} values in all; at most {MAX_PARAMETER_VALUES:,} are accepted")
            return False
        if clean:  # what travels: the describe request carries them, a few hundred bytes besides
            import msgpack

            try:
                size = len(msgpack.packb(params, use_bin_type=True))
            except (TypeError, ValueError, OverflowError) as exc:
                problems.append(f"{where}: cannot be encoded for the describe request: {exc}")
                return False
            room = MAX_MESSAGE_BYTES - 4096
            if size > room:
                problems.append(f"{where}: {size:,} bytes as msgpack; at most {room:,} fit in the describe "
                                f"request ({MAX_MESSAGE_BYTES // 2**20} MiB with its other fields)")
                return False
        return True

    walk(raw, [], subsystem=False)
    return problems


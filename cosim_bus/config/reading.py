"""Reading a system file: at most :data:`~.schema.MAX_FILE_BYTES` of UTF-8 TOML, also where it nests deeper
than the TOML parser's recursion allows (those values are cut out first and reported by :mod:`.values`).
"""

from __future__ import annotations

import codecs
import re
import secrets
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .schema import MAX_DEPTH, MAX_FILE_BYTES

__all__ = ["read_text", "loads", "TooDeep"]


def read_text(path: Path) -> str:
    """The text of the system file ``path``: at most :data:`MAX_FILE_BYTES` of UTF-8."""
    where = str(path)
    try:
        if path.is_dir():
            raise IsADirectoryError(where)
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)  # bounded: a pipe or a device need not end
    except (FileNotFoundError, NotADirectoryError):
        raise ConfigError(f"system file {path} does not exist") from None
    except IsADirectoryError:
        tomls = sorted(path.glob("*.toml")) if path.is_dir() else []
        example = f", e.g. {tomls[0]}" if tomls else ""
        raise ConfigError(f"is a directory, not a system file (give a .toml file{example})", source=where) from None
    except PermissionError:
        raise ConfigError("cannot be read: permission denied", source=where) from None
    except OSError as exc:
        raise ConfigError(f"cannot be read: {exc.strerror or exc}", source=where) from None
    if len(data) > MAX_FILE_BYTES:
        try:
            size = path.stat().st_size
        except OSError:
            size = 0
        got = f"{size:,} bytes" if size > MAX_FILE_BYTES else f"more than {MAX_FILE_BYTES:,} bytes"
        raise ConfigError(f"{got}; a system file may have at most {MAX_FILE_BYTES:,} bytes "
                          f"({MAX_FILE_BYTES // 2**20} MiB)", source=where)
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        raise ConfigError("not UTF-8 text: it starts with a UTF-16 byte-order mark; save it as UTF-8",
                          source=where)
    try:
        return data.decode("utf-8-sig")  # a leading byte-order mark is dropped
    except UnicodeDecodeError as exc:
        at = exc.start + (len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0)
        line = data.count(b"\n", 0, at) + 1
        raise ConfigError(f"not UTF-8 text (byte 0x{data[at]:02x} at offset {at}, line {line}); "
                          "save it as UTF-8", source=where) from None


@dataclass(frozen=True)
class TooDeep:
    """What replaced, to read the file at all, an array or inline table ``depth`` levels deep."""

    depth: int


#: Reading a file that nests deeper than Python's recursion allows, the values that open this many levels
#: down are replaced before parsing: far above MAX_DEPTH, so that whatever holds them is reported.
_CUT_AT = 64
_TOKEN = re.compile(r'"""|\'\'\'|["\'#\[\]{}=\n]')
_BASIC_REST = re.compile(r'[^"\\\n]*(?:\\.[^"\\\n]*)*"?')
_LITERAL_REST = re.compile(r"[^'\n]*'?")


def loads(text: str) -> dict[str, Any]:
    """``tomllib.loads``, also for arrays and inline tables nested too deep for its recursion.

    Those are read with their deepest part replaced by a :class:`TooDeep`, which :func:`check_values`
    reports under the key that holds it.

    Raises
    ------
    tomllib.TOMLDecodeError
        The text is not TOML.
    ConfigError
        The text nests too deep to be read at all.
    """
    try:
        return tomllib.loads(text)
    except RecursionError:
        pass
    cut, depths = _cut_deep_values(text, _CUT_AT)
    try:
        data = tomllib.loads(cut)
    except RecursionError:
        raise ConfigError(f"arrays or inline tables nested too deep to read; at most {MAX_DEPTH} levels are "
                          "accepted") from None
    todo: list[Any] = [data]
    while todo:
        node = todo.pop()
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in items:
            if isinstance(v, str) and v in depths:
                node[k] = TooDeep(depths[v])
            elif isinstance(v, dict | list):
                todo.append(v)
    return data


def _end_of_multiline(text: str, pos: int, quotes: str) -> int:
    """Where the multi-line string whose content starts at ``pos`` ends (after its closing quotes)."""
    while True:
        i = text.find(quotes, pos)
        if i < 0:
            return len(text)
        if quotes == '"""':
            j = i
            while j > pos and text[j - 1] == "\\":
                j -= 1
            if (i - j) % 2:  # an escaped quote
                pos = i + 1
                continue
        end = i + 3
        while end < len(text) and end - i < 5 and text[end] == quotes[0]:  # up to two quotes of content
            end += 1
        return end


def _cut_deep_values(text: str, at: int) -> tuple[str, dict[str, int]]:
    """``text`` with each array or inline table that opens ``at`` levels down in a value replaced by a
    placeholder string; and {placeholder: how many levels deep what it replaced was}.

    A lexer just good enough for that: strings, comments, table headers and values; it runs only on a
    file too deep for the parser, and the parser reads what it returns.
    """
    nonce = "\0" + secrets.token_hex(8)
    pieces: list[str] = []
    depths: dict[str, int] = {}
    opens: list[str] = []  # the arrays and inline tables open here
    in_value = False
    cut_from, deepest, last, pos = -1, 0, 0, 0

    def cut(end: int, newlines: bool) -> None:
        name = f"{nonce}:{len(depths)}"
        depths[name] = deepest - at
        pieces.extend((text[last:cut_from], f'"\\u0000{name[1:]}"', "\n" * (text.count("\n", cut_from, end)
                                                                          if newlines else 0)))

    while m := _TOKEN.search(text, pos):
        tok, pos = m.group(), m.end()
        if tok in ('"""', "'''"):
            pos = _end_of_multiline(text, pos, tok)
        elif tok == '"':
            pos = _BASIC_REST.match(text, pos).end()  # type: ignore[union-attr]  # it matches the empty string
        elif tok == "'":
            pos = _LITERAL_REST.match(text, pos).end()  # type: ignore[union-attr]
        elif tok == "#":
            nl = text.find("\n", pos)
            pos = len(text) if nl < 0 else nl
        elif not in_value:
            in_value = tok == "="  # brackets before the "=" are a table header
        elif tok in "[{":
            opens.append(tok)
            if cut_from < 0 and len(opens) == at + 1:
                cut_from, deepest = m.start(), len(opens)
            deepest = max(deepest, len(opens))
        elif tok in "]}":
            if opens:
                opens.pop()
            if cut_from >= 0 and len(opens) == at:
                cut(pos, opens[-1] == "[")  # newlines may stand in an array, not in an inline table
                last, cut_from = pos, -1
        elif tok == "\n" and not opens:
            in_value = False
    if cut_from >= 0:  # never closed: the parser says so at the end
        cut(len(text), False)
        last = len(text)
    pieces.append(text[last:])
    return "".join(pieces), depths


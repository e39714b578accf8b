"""The system description file (TOML), validated once at the edge.

::

    [run]          dt, t_end, tol
    [coordinator]  lambda, n, eps0, fd_step, zquery, jacobian, s_limit
    [[subsystem]]  name, source, [subsystem.parameters], [subsystem.inputs]
    [[boundary]]   name, initial
    [[constraint]] name, b0, outputs = {"A.y" = 1.0, ...}, boundary = {z = 1.0, ...}
    [[junction]]   name, kind, initial, eliminate, [[junction.bond]] (subsystem, effort, flow, sign, ...)

A ``[[junction]]`` declares a bond-graph junction by its bonds; the handshake compiles it into boundary
variables, constraints and input links (``cosim_bus.numerics.junctions``).

An input is fed by a boundary variable (``u = "z"``), by another subsystem's output (``u = "B.y"``) or by
an affine combination (``u = { from = ["z", "B.y"], gain = [1.0, -2.0], offset = 0.5 }``).

``--set TABLE.KEY=VALUE`` overrides any value before validation; entries of the array tables are chosen
by name: ``--set subsystem.A.parameters.fct=atan``, ``--set boundary.z.initial=10``, the bonds of a
junction by subsystem: ``--set junction.node.bond.C1.initial=0.5``. Unknown keys are
errors. :func:`load_system` raises one :class:`ConfigError` listing every problem it found.

Bounds, checked before anything starts (an override's value is checked like the file's):

- the file is UTF-8 text (a leading byte-order mark is allowed) of at most 16 MiB
  (:data:`MAX_FILE_BYTES`, the wire limit of one message): a directory, another encoding or a larger file
  is refused, naming the file;
- no value nests arrays and inline tables more than 32 levels deep (:data:`MAX_DEPTH`; a matrix is 2);
  a deeper one is refused naming its key, however deep it is;
- ``[subsystem.parameters]`` travel to the subsystem in its describe request (msgpack), so every value
  must be a string, a boolean, a 64-bit integer or a finite float (``nan`` and ``inf`` are never a valid
  parameter: each is refused naming its place, ``subsystem.A.parameters.x0[0]``), or an array or table of
  these; TOML dates and times are refused (write them as strings). One subsystem's parameters hold at most
  100,000 values in all (:data:`MAX_PARAMETER_VALUES`, about 0.9 MB of float64, far below the wire
  limit), and their encoding must fit in one message.
"""

from __future__ import annotations

import codecs
import datetime
import math
import os
import re
import secrets
import tomllib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeGuard, cast

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import ConfigError
from .protocol.codec import MAX_MESSAGE_BYTES

__all__ = [
    "RunSettings",
    "CoordinatorSettings",
    "InputLink",
    "SubsystemSpec",
    "BoundarySpec",
    "ConstraintSpec",
    "BondSpec",
    "JunctionSpec",
    "SystemConfig",
    "SystemFile",
    "load_system",
    "parse_system",
    "apply_overrides",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_PARAMETER_VALUES",
]

#: The largest system file read: the wire limit of one message (16 MiB).
MAX_FILE_BYTES = MAX_MESSAGE_BYTES
#: The most levels of arrays and inline tables a value may nest (a vector: 1, a matrix: 2).
MAX_DEPTH = 32
#: The most values (numbers, strings, booleans) in one subsystem's parameters, all of them together.
MAX_PARAMETER_VALUES = 100_000

Name = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_-]{0,63}$",
                            description="letters, digits, '_' and '-', starting with a letter or '_'")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class RunSettings(_Table):
    """``[run]``: the macro time grid."""

    dt: Positive = Field(description="macro step, s")
    t_end: Positive = Field(description="end time, s (a multiple of dt)")
    tol: Positive = Field(1e-2, description="|s| and |g| below this on the second half count as converged")

    @property
    def steps(self) -> int:
        return round(self.t_end / self.dt)


class CoordinatorSettings(_Table):
    """``[coordinator]``: the sliding-mode control law."""

    lam: Positive = Field(0.5, alias="lambda", description="sliding-surface time constant lambda, s")
    n: int = Field(1, ge=1, le=100_000, description="fast iterations per step (1: single-rate)")
    eps0: Positive = Field(1.0, description="saturation threshold on each z update")
    fd_step: float = Field(1e-6, gt=0, lt=1, description="relative central-difference step for J")
    zquery: Literal["window", "exact"] = Field(
        "window", description="window: each step reply carries y^(q) over the reachable window of z as a "
        "Chebyshev series and the coordinator iterates locally; exact: one round trip per fast iteration")
    window_tol: float = Field(1e-10, gt=0, lt=1, description="accepted relative error of the window series")
    window_max_samples: int = Field(129, ge=2, le=4096, description="most samples of y^(q) per window")
    window_growth: float = Field(4.0, ge=1, allow_inf_nan=False,
                                 description="window half-width: this many times the largest recent |dz|")
    jacobian: Literal["auto", "fd"] = Field(
        "auto", description="auto: analytic dy^(q)/du where a subsystem offers it; fd: always differences")
    s_limit: Positive = Field(1e6, description="|s| above this stops the run as diverged")
    diverge_window: int = Field(10, ge=2, le=10_000,
                                description="|s| rising at each of this many steps in a row ...")
    diverge_growth: float = Field(100.0, gt=1, allow_inf_nan=False,
                                  description="... by this factor overall stops the run as diverged")
    coupling: Literal["hold", "extrapolate", "iterate"] = Field(
        "hold", description="how z varies over a step: hold (held, the paper's scheme, first order); extrapolate "
        "(the polynomial through the last z's, one pass); iterate (through the last z's and the step's own end "
        "value, the step repeated from the subsystems' checkpoints until that value settles)")
    coupling_order: int = Field(1, ge=1, le=4, description="degree of the polynomial of z over a step "
                                "(extrapolate and iterate)")
    coupling_tol: float = Field(1e-9, gt=0, lt=1, description="iterate: the step is repeated until z at its end "
                                "moves less than this, relative to max(1, |z|)")
    coupling_max_passes: int = Field(12, ge=2, le=64, description="iterate: the most passes of one step (the "
                                     "last is kept, and counted in the summary, when they do not settle); the "
                                     "first step's start-up (coupling_order >= 2) takes at most as many sweeps of "
                                     "coupling_order passes")


class InputLink(_Table):
    """An input fed by an affine combination: offset + sum(gain_k * source_k)."""

    from_: str | list[str] = Field(alias="from", description="boundary variable 'z' or output 'B.y'")
    gain: Finite | list[Finite] = 1.0
    offset: Finite = 0.0

    def terms(self) -> list[tuple[str, float]]:
        sources = [self.from_] if isinstance(self.from_, str) else list(self.from_)
        gains = [self.gain] * len(sources) if isinstance(self.gain, float | int) else list(self.gain)
        return list(zip(sources, (float(g) for g in gains)))


class SubsystemSpec(_Table):
    """``[[subsystem]]``: where a subsystem comes from, its parameters and what feeds its inputs."""

    name: Name
    source: str = Field(description="'path/to/file.py:Class' or 'path/to/part.fmu' (relative to this file), or "
                                    "'module:Class'")
    parameters: dict[str, Any] = Field(
        default_factory=dict, description="keyword arguments of the subsystem's class, sent to it in the "
        "describe request: strings, booleans, 64-bit integers, finite numbers (never nan or inf), and arrays "
        f"and tables of these; nested at most {MAX_DEPTH} levels deep, at most {MAX_PARAMETER_VALUES:,} "
        "values in all")
    inputs: dict[str, str | InputLink] = Field(default_factory=dict)
    orders: dict[str, Annotated[int, Field(ge=0)]] = Field(
        default_factory=dict, description="relative orders the integrator expects, {output = q}: checked "
        "against the subsystem's own description before step 0")

    def links(self) -> dict[str, InputLink]:
        return {k: (InputLink(**{"from": v}) if isinstance(v, str) else v) for k, v in self.inputs.items()}


class BoundarySpec(_Table):
    """``[[boundary]]``: a boundary variable owned by the coordinator, and its initial value."""

    name: Name
    initial: Finite = 0.0
    unit: str = ""


class ConstraintSpec(_Table):
    """``[[constraint]]``: g = b0 + sum B y + sum C z = 0."""

    name: Name
    b0: Finite = 0.0
    outputs: dict[str, Finite] = Field(default_factory=dict, description="{'A.y' = coefficient}")
    boundary: dict[str, Finite] = Field(default_factory=dict, description="{z = coefficient}")


class BondSpec(_Table):
    """``[[junction.bond]]``: the ports of one subsystem on a junction; causality comes from its description."""

    subsystem: Name
    effort: Name | None = Field(None, description="port carrying the effort (voltage, pressure, force)")
    flow: Name | None = Field(None, description="port carrying the flow (current, mass flow, velocity)")
    displacement: Name | None = Field(
        None, description="common-flow junction: an output with the time integral of the flow (a position); "
        "when every flow provider names one, their equality rows compare displacements (drift-free)")
    momentum: Name | None = Field(
        None, description="common-effort junction: an output with the time integral of the effort")
    sign: Literal[1, -1] = Field(
        1, description="1: the summed variable (flow at a common-effort junction, effort at a common-flow "
        "one) is counted into this element; -1: the port counts it out of the element")
    initial: Finite | None = Field(
        None, description="initial value of this element's summed input when it becomes a boundary variable "
        "(vector conflict)")


class JunctionSpec(_Table):
    """``[[junction]]``: a common-effort (0) or common-flow (1) junction joining two or more bonds."""

    name: Name
    kind: Literal["common-effort", "common-flow"] = Field(
        description="common-effort (0-junction: efforts equal, flows sum to zero) or common-flow "
        "(1-junction: flows equal, efforts sum to zero)")
    initial: Finite | None = Field(
        None, description="initial value of the common variable when no bond outputs it (scalar conflict)")
    eliminate: bool = Field(
        False, description="vector conflict: solve the Kirchhoff row for the last provider's summed input "
        "(one boundary variable and one constraint fewer, the paper's Eq. 2)")
    bonds: list[BondSpec] = Field(alias="bond", min_length=2)


class SystemConfig(_Table):
    """A whole system file."""

    title: str = ""
    ssp: str = Field("", description="an SSP archive (relative to this file) whose FMU components and connections "
                                     "become subsystems and input links (cosim_bus.ssp)")
    run: RunSettings
    coordinator: CoordinatorSettings = CoordinatorSettings()
    subsystems: list[SubsystemSpec] = Field(alias="subsystem", min_length=1)
    boundaries: list[BoundarySpec] = Field(default_factory=list, alias="boundary")
    constraints: list[ConstraintSpec] = Field(default_factory=list, alias="constraint")
    junctions: list[JunctionSpec] = Field(default_factory=list, alias="junction")

    def subsystem(self, name: str) -> SubsystemSpec:
        return next(s for s in self.subsystems if s.name == name)


@dataclass(frozen=True)
class SystemFile:
    """A validated system and where it came from (relative ``source`` paths resolve against it)."""

    config: SystemConfig
    path: Path | None = None

    @property
    def base_dir(self) -> Path:
        return self.path.parent if self.path is not None else Path.cwd()


# -- loading ------------------------------------------------------------------------------------------
_ARRAYS = {"subsystem", "boundary", "constraint", "junction"}
_TABLES: dict[str, type[BaseModel]] = {
    "": SystemConfig, "run": RunSettings, "coordinator": CoordinatorSettings,
    "subsystem": SubsystemSpec, "boundary": BoundarySpec, "constraint": ConstraintSpec,
    "junction": JunctionSpec, "bond": BondSpec,
}


def load_system(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> SystemFile:
    """Read, override and validate a system file.

    Raises
    ------
    ConfigError
        Listing every problem, each naming its field and what to change.
    """
    path = Path(path)
    text = _read_text(path)
    try:
        raw = _loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=str(path)) from None
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    if raw.get("ssp"):
        from .ssp import expand_ssp

        try:
            raw = expand_ssp(raw, path.resolve().parent)
        except ConfigError as exc:
            raise ConfigError(exc.problems, source=str(path)) from None
    return SystemFile(parse_system(raw, overrides, source=str(path)), path.resolve())


def _read_text(path: Path) -> str:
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


def parse_system(raw: dict[str, Any], overrides: Sequence[str] = (), source: str | None = None) -> SystemConfig:
    """Validate an already-parsed system (a dict as from TOML) after applying ``overrides``."""
    problems = apply_overrides(raw, overrides)  # an override that cannot apply is left out, and listed
    problems += check_values(raw)  # what cannot be handled or sent is cut out, and listed
    try:
        config = SystemConfig.model_validate(raw)
    except ValidationError as exc:
        # every problem at once: the cross-table checks run on what is valid of the file
        problems += _explain(exc, raw)
        problems += [p for p in _cross_check_salvaged(raw) if p not in problems]
        raise ConfigError(problems, source=source) from None
    problems += cross_check(config)
    if problems:
        raise ConfigError(problems, source=source)
    return config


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
            value = _loads(f"v = {text.strip()}")["v"]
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
                    if part in _ARRAYS and i == 0:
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
            elif isinstance(old, dict) and not isinstance(value, dict):
                problems.append(f"--set {key}: {key} is a table; set one of its keys instead")
            else:
                node[parts[-1]] = value
    return problems


# -- values that cannot be handled or sent --------------------------------------------------------------
class _Cut:
    """Stands in for a value already reported (too deep, too many values): nothing more is said about it."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<reported>"

    def __copy__(self) -> _Cut:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> _Cut:
        return self


_CUT = _Cut()


@dataclass(frozen=True)
class _TooDeep:
    """What replaced, to read the file at all, an array or inline table ``depth`` levels deep."""

    depth: int


#: Reading a file that nests deeper than Python's recursion allows, the values that open this many levels
#: down are replaced before parsing: far above MAX_DEPTH, so that whatever holds them is reported.
_CUT_AT = 64
_TOKEN = re.compile(r'"""|\'\'\'|["\'#\[\]{}=\n]')
_BASIC_REST = re.compile(r'[^"\\\n]*(?:\\.[^"\\\n]*)*"?')
_LITERAL_REST = re.compile(r"[^'\n]*'?")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _loads(text: str) -> dict[str, Any]:
    """``tomllib.loads``, also for arrays and inline tables nested too deep for its recursion.

    Those are read with their deepest part replaced by a :class:`_TooDeep`, which :func:`check_values`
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
                node[k] = _TooDeep(depths[v])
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


_NESTED = (dict, list, tuple, _TooDeep)


def _shape(value: Any) -> tuple[int, int]:
    """How many levels of arrays and tables ``value`` nests, and how many scalars it holds.

    Iterative: a value may be thousands of levels deep, or hold millions of values.
    """
    if isinstance(value, _TooDeep):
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
            if isinstance(v, _TooDeep):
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
                    node[key] = _CUT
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
                node[key] = _CUT

    def _parameters_ok(where: str, params: dict[str, Any]) -> bool:
        """Check one subsystem's parameters; False when they are to be taken out as a whole."""
        total, clean = 0, True
        for name in list(params):
            field = f"{where}.{_key(name)}"
            depth, count = _shape(params[name])
            if depth > MAX_DEPTH:
                problems.append(f"{field}: nested {depth:,} levels deep; at most {MAX_DEPTH} are accepted")
                params[name], clean = _CUT, False
            elif count > MAX_PARAMETER_VALUES:
                problems.append(f"{field}: {count:,} values; at most {MAX_PARAMETER_VALUES:,} are accepted")
                params[name], clean = _CUT, False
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


#: Models an entry can be validated as; pydantic names the member of a union in an error's location.
_MODELS: dict[str, type[BaseModel]] = {m.__name__: m for m in (*_TABLES.values(), cast(type[BaseModel], InputLink))}


def _union_member(part: Any, node: Any) -> TypeGuard[str]:
    """Whether ``part`` of an error location is a union member pydantic inserted ("str", "InputLink")."""
    if not isinstance(part, str) or (isinstance(node, dict) and part in node):
        return False
    return part in _MODELS or part in {"str", "int", "float", "bool"} or part.startswith(("list[", "dict["))


def _fits(member: str, value: Any) -> bool:
    """Whether the user wrote ``value`` in the shape of the union member (a table, an array, a value)."""
    if member in _MODELS or member.startswith("dict["):
        return isinstance(value, dict)
    if member.startswith("list["):
        return isinstance(value, list)
    return not isinstance(value, dict | list)


def _short(text: str, limit: int = 80) -> str:
    """``text``, or its start and end around "...", when longer than ``limit``."""
    return text if len(text) <= limit else f"{text[:limit // 2 - 2]} ... {text[-(limit // 2 - 3):]}"


def _explain(exc: ValidationError, raw: dict[str, Any]) -> list[str]:
    """Turn pydantic's errors into lines that name the field as the user wrote it.

    Where a value may take several shapes (``u = "z"`` or ``u = { from = ... }``), only the errors of the
    shape the user wrote are kept.
    """
    entries: list[tuple[str, list[tuple[str, bool]]]] = []
    for err in exc.errors():
        if err.get("input") is _CUT and err["type"] != "extra_forbidden":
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
                model = _TABLES.get(str(part), model)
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
            line = f"{where}: {msg[:1].lower()}{msg[1:]}{shown}"
        entries.append((line, unions))
    fitting = {where for _, unions in entries for where, fits in unions if fits}
    lines: list[str] = []
    for line, unions in entries:
        if any(not fits and where in fitting for where, fits in unions):
            continue  # the error of a shape the user did not write, where another shape fits
        if line not in lines:
            lines.append(line)
    return lines


def cross_check(config: SystemConfig) -> list[str]:
    """Problems that involve more than one table: names, references, counts, the time grid."""
    problems: list[str] = []
    subs = {s.name for s in config.subsystems}
    bounds = {b.name for b in config.boundaries}
    for table, names in (("subsystem", [s.name for s in config.subsystems]),
                         ("boundary", [b.name for b in config.boundaries]),
                         ("constraint", [c.name for c in config.constraints]),
                         ("junction", [j.name for j in config.junctions])):
        for n in sorted({n for n in names if names.count(n) > 1}):
            problems.append(f"{table}.{n}: the name is used by more than one [[{table}]]; rename one")

    def check_output(ref: str, where: str) -> None:
        sub, dot, port = ref.partition(".")
        if not dot or not port:
            problems.append(f"{where}: {ref!r} is not SUBSYSTEM.OUTPUT")
        elif sub not in subs:
            problems.append(f"{where}: no subsystem named {sub!r} (have: {', '.join(sorted(subs))})")

    for s in config.subsystems:
        for port, link in s.links().items():
            where = f"subsystem.{s.name}.inputs.{port}"
            terms = link.terms()
            n_from = 1 if isinstance(link.from_, str) else len(link.from_)
            if len(terms) != n_from:
                problems.append(f"{where}: 'gain' has {len(terms)} entries for {n_from} sources in 'from'")
            if n_from == 0:
                problems.append(f"{where}: 'from' names no source")
            for src, _ in terms:
                if "." in src:
                    check_output(src, where)
                elif src not in bounds:
                    problems.append(f"{where}: no boundary variable named {src!r} "
                                    f"(have: {', '.join(sorted(bounds)) or 'none'}); "
                                    "name a [[boundary]] or an output as SUBSYSTEM.OUTPUT")
    for c in config.constraints:
        if not c.outputs and not c.boundary:
            problems.append(f"constraint.{c.name}: has no terms; give 'outputs' and/or 'boundary'")
        for ref in c.outputs:
            check_output(ref, f"constraint.{c.name}.outputs")
        for b in c.boundary:
            if b not in bounds:
                problems.append(f"constraint.{c.name}.boundary: no boundary variable named {b!r}")
    if len(config.constraints) != len(config.boundaries):
        problems.append(
            f"there are {len(config.boundaries)} [[boundary]] variables and {len(config.constraints)} "
            "[[constraint]] rows: the coordinator needs exactly one constraint per boundary variable")
    if not config.boundaries and not config.junctions:
        problems.append("no [[boundary]] variable: declare at least one, with a [[constraint]] for it")
    problems += _check_junctions(config)
    steps = config.run.t_end / config.run.dt
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps) or round(steps) < 1:
        problems.append(f"run.t_end: {config.run.t_end} is not a whole number of steps of run.dt = "
                        f"{config.run.dt}; make t_end a multiple of dt")
    if not math.isfinite(steps) or steps > 1e9:
        problems.append("run.t_end / run.dt: more than 1e9 steps; increase dt or shorten t_end")
    return problems


def _check_junctions(config: SystemConfig) -> list[str]:
    """What the file alone says about the junctions (causality needs the subsystems' descriptions)."""
    problems: list[str] = []
    subs = {s.name: s for s in config.subsystems}
    owner: dict[str, str] = {}  # SUBSYSTEM.PORT -> the junction whose bond names it
    seen: set[str] = set()
    for j in config.junctions:
        if j.name in seen:
            continue  # a repeated name is reported as such; its ports would only repeat the news
        seen.add(j.name)
        for b in j.bonds:
            where = f"junction.{j.name}.bond.{b.subsystem}"
            if b.subsystem not in subs:
                problems.append(f"{where}: no subsystem named {b.subsystem!r} (have: {', '.join(sorted(subs))})")
                continue
            ports = [p for p in (b.effort, b.flow, b.displacement, b.momentum) if p is not None]
            if b.effort is None and b.flow is None and (b.displacement is None) == (b.momentum is None):
                problems.append(f"{where}: names no port; give 'effort' and/or 'flow'")
            if b.displacement is not None and j.kind == "common-effort":
                problems.append(f"{where}.displacement: the integral of the flow is compared only at a "
                                "common-flow junction; use 'momentum' (the integral of the effort) here")
            if b.momentum is not None and j.kind == "common-flow":
                problems.append(f"{where}.momentum: the integral of the effort is compared only at a "
                                "common-effort junction; use 'displacement' (the integral of the flow) here")
            for p in ports:
                if ports.count(p) > 1:
                    problems.append(f"{where}: port {p!r} is named twice; each of its ports carries one variable")
                    break
            for p in dict.fromkeys(ports):
                ref = f"{b.subsystem}.{p}"
                if ref in owner:
                    other = owner[ref]
                    problems.append(
                        f"{where}: port {ref} is already a bond of junction {other}" +
                        (" (twice in this junction)" if other == j.name else "") +
                        "; a port is one end of one bond: give each junction its own port of "
                        f"{b.subsystem}, or join the elements at one junction")
                else:
                    owner[ref] = j.name
                if p in subs[b.subsystem].inputs:
                    problems.append(f"subsystem.{b.subsystem}.inputs.{p}: the input is also a bond port of "
                                    f"junction {j.name}, which feeds it; remove one of the two")
    return problems


# -- every problem at once ----------------------------------------------------------------------------
_DROP = object()
#: Stand-in for a [run] table with errors, so that the other tables can still be cross-checked.
_RUN_STANDIN = {"dt": 1.0, "t_end": 1.0}
#: How cross-check problems name a missing entry of an array table (one taken out while salvaging).
_MISSING = {"subsystem": "no subsystem named", "boundary": "no boundary variable named"}


def _cross_check_salvaged(raw: dict[str, Any]) -> list[str]:
    """:func:`cross_check` on the valid part of a file that failed validation.

    The values with errors are taken out (a whole entry of an array table when its name or a required
    key is wrong; the [run] table is replaced by a stand-in) and the cross-table problems that involve
    what was taken out are not reported: they would repeat, or follow from, the errors already listed.
    """
    import copy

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
        if path[0] in _ARRAYS:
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
        if path[0] in _ARRAYS and len(path) == 2:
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

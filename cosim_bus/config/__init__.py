"""The system description file (TOML), validated once at the edge.

The package, one file a task: :mod:`.schema` (the tables as pydantic models, and the bounds),
:mod:`.reading` (a file's bytes to a dict), :mod:`.ssp` (an SSP archive's components and connections as
subsystems and links), :mod:`.overrides` (``--set``), :mod:`.values` (what cannot be held or sent),
:mod:`.checks` (problems across tables), :mod:`.explain` (every problem at once, in the file's words) and
:mod:`.resolved` (the frozen settings the runtime uses, :func:`resolve`). :func:`load_system` and
:func:`parse_system` are the entry points; the runtime receives a :class:`SystemFile` and reads its
``settings``.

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

import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..errors import ConfigError
from .checks import cross_check
from .explain import cross_check_salvaged, explain
from .overrides import apply_overrides
from .reading import loads, read_text
from .resolved import Settings, SystemFile, resolve
from .schema import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_PARAMETER_VALUES,
    BondSpec,
    BoundarySpec,
    ConstraintSpec,
    CoordinatorSettings,
    InputLink,
    JunctionSpec,
    RunSettings,
    SubsystemSpec,
    SystemConfig,
)
from .values import check_values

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
    "Settings",
    "resolve",
    "load_system",
    "parse_system",
    "apply_overrides",
    "cross_check",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_PARAMETER_VALUES",
]


def load_system(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> SystemFile:
    """Read, override and validate a system file.

    Raises
    ------
    ConfigError
        Listing every problem, each naming its field and what to change.
    """
    path = Path(path)
    text = read_text(path)
    try:
        raw = loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=str(path)) from None
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    base = path.resolve().parent
    return SystemFile(parse_system(raw, overrides, source=str(path), base_dir=base), path.resolve())


def parse_system(raw: dict[str, Any], overrides: Sequence[str] = (), source: str | None = None,
                 base_dir: Path | None = None) -> SystemConfig:
    """Validate an already-parsed system (a dict as from TOML) after applying ``overrides``.

    A system that names an SSP archive (``ssp = "plant.ssp"``) has it expanded first, relative to
    ``base_dir`` (the system file's folder; the current directory for a dict).
    """
    if isinstance(raw, dict) and raw.get("ssp"):
        from .ssp import expand_ssp

        try:
            raw = expand_ssp(raw, Path.cwd() if base_dir is None else base_dir)
        except ConfigError as exc:
            raise ConfigError(exc.problems, source=source) from None
    problems = apply_overrides(raw, overrides)  # an override that cannot apply is left out, and listed
    problems += check_values(raw)  # what cannot be handled or sent is cut out, and listed
    try:
        config = SystemConfig.model_validate(raw)
    except ValidationError as exc:
        # every problem at once: the cross-table checks run on what is valid of the file
        problems += explain(exc, raw)
        problems += [p for p in cross_check_salvaged(raw) if p not in problems]
        raise ConfigError(problems, source=source) from None
    problems += cross_check(config)
    if problems:
        raise ConfigError(problems, source=source)
    return config

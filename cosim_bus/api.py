"""Run a system from Python and get its results as arrays: :func:`simulate` and its :class:`Result`.

::

    import cosim_bus

    result = cosim_bus.simulate("examples/paper/fig6a.toml")
    result.t, result.z["z"], result.g["g"], result["A.y"], result.summary.converged

This module stays light at import: numpy, the configuration, the coordinator and the transports
(pydantic, msgpack, zenoh) are imported when :func:`simulate` is called.
"""

from __future__ import annotations

import copy
import math
import numbers
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

from .errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

    from .runtime.results import RunSummary

__all__ = ["Result", "simulate"]

Transport = Literal["memory", "zenoh"]
_TRANSPORTS = ("memory", "zenoh")


@dataclass(frozen=True, eq=False)
class Result:
    """The results of one run: one row per completed step (step 0, the initial state, included).

    ``columns`` maps every column of ``results.csv`` to a read-only array (``t``, ``z.<boundary>``,
    ``s.<constraint>``, ``g.<constraint>``, ``<subsystem>.<output>``, ``remnant``); ``result[name]`` is
    ``result.columns[name]``. ``z``, ``s`` and ``g`` hold the same arrays by boundary or constraint name
    (``result.z["z"]``), ``outputs`` by ``<subsystem>.<output>``. A run that diverged or failed keeps the
    steps it completed: see ``status`` and ``summary.message``.
    """

    t: np.ndarray
    columns: Mapping[str, np.ndarray]
    z: Mapping[str, np.ndarray]
    s: Mapping[str, np.ndarray]
    g: Mapping[str, np.ndarray]
    outputs: Mapping[str, np.ndarray]
    summary: RunSummary
    out: Path | None  # the run's directory (results.csv, summary.json, logs/), or None if it was temporary

    @property
    def status(self) -> str:
        """``completed``, ``diverged`` or ``failed``."""
        return self.summary.status

    @property
    def converged(self) -> bool:
        """Completed, with late max |g| and |s| below the tolerance."""
        return self.summary.converged

    @property
    def names(self) -> list[str]:
        """The column names, in the order of ``results.csv``."""
        return list(self.columns)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; the columns are {', '.join(self.columns)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        """The number of rows (completed steps + 1 for the initial state; 0 if no step was written)."""
        return len(self.t)

    def __repr__(self) -> str:
        return (f"Result(status={self.status!r}, converged={self.converged}, rows={len(self)}, "
                f"columns={self.names!r}, out={None if self.out is None else str(self.out)!r})")


def simulate(system: str | os.PathLike[str] | Mapping[str, Any], *, transport: Transport = "memory",
             out: str | os.PathLike[str] | None = None, overrides: Sequence[str] = (),
             wait: float = 30.0, timeout: float = 2.0) -> Result:
    """Run a system and return its results as arrays, as ``cosim run`` does on the command line.

    Parameters
    ----------
    system
        A system file (TOML), or the dict such a file parses into. A dict's relative ``source`` paths
        resolve against the current directory; a file's against the file's folder.
    transport
        ``"memory"``: every subsystem in this process. ``"zenoh"``: each subsystem in its own
        ``cosim serve`` process on a Zenoh bus on 127.0.0.1, started and stopped here.
    out
        The directory for ``results.csv``, ``summary.json`` (and ``logs/`` for zenoh), kept afterwards.
        ``None``: a temporary directory, removed once the results are read.
    overrides
        ``"TABLE.KEY=VALUE"`` strings, as ``cosim run --set`` takes: ``("coordinator.lambda=0.2",)`` (a list
        or a tuple of them, or one string).
    wait, timeout
        Zenoh only: seconds to wait for the subsystems to come up (a finite number >= 0), and for each reply
        (a finite number > 0); checked whatever the transport.

    Returns
    -------
    Result
        Also for a run that diverged or failed (``result.status``, ``result.summary.message``), with the
        steps it completed.

    Raises
    ------
    ConfigError
        The system, an override or an argument is wrong (what ``cosim run`` exits 2 for), every problem
        listed, each naming the argument or the key; nothing ran.
    """
    problems, given = _argument_problems(system, transport, out, overrides, wait, timeout)
    if problems:  # the system's own problems too, in the same error, as cosim run lists them
        if isinstance(system, str | os.PathLike | Mapping):
            try:
                _load(system, given)
            except ConfigError as exc:
                problems += [f"{exc.source}: {p}" if exc.source else p for p in exc.problems]
        raise ConfigError(problems)
    source, loaded = _load(system, given)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="cosim-") as tmp:
            return _run(loaded, Path(tmp), transport, source, wait, timeout, keep=False)
    return _run(loaded, Path(out), transport, source, wait, timeout, keep=True)


def _argument_problems(system: object, transport: object, out: object, overrides: object, wait: object,
                       timeout: object) -> tuple[list[str], tuple[str, ...]]:
    """What is wrong with the arguments of :func:`simulate`, each naming the argument and what it takes, and
    the overrides as a tuple (empty where they are wrong: the system is then read without them)."""
    problems = []
    if not isinstance(system, str | os.PathLike | Mapping):
        problems.append(f"system: expected a path to a system file or a dict, got {_kind(system)}")
    if not (isinstance(transport, str) and transport in _TRANSPORTS):
        problems.append(f"transport: expected 'memory' or 'zenoh', got {transport!r}")
    if out is not None and not isinstance(out, str | os.PathLike):
        problems.append(f"out: expected the path of a directory (str or os.PathLike) or None, got {_kind(out)}")
    given: tuple[str, ...] = ()
    if isinstance(overrides, str):
        given = (overrides,)
    elif isinstance(overrides, Sequence) and not isinstance(overrides, bytes | bytearray):
        wrong = [f"overrides[{i}]: expected a 'TABLE.KEY=VALUE' string, got {_kind(item)}"
                 for i, item in enumerate(overrides) if not isinstance(item, str)]
        problems += wrong
        given = () if wrong else tuple(overrides)
    else:
        problems.append("overrides: expected a 'TABLE.KEY=VALUE' string or a list of them, e.g. "
                        f"['run.t_end=30'], got {_kind(overrides)}")
    for name, value, positive in (("wait", wait, False), ("timeout", timeout, True)):
        if not _seconds(value, positive):
            problems.append(f"{name}: expected a finite number of seconds {'> 0' if positive else '>= 0'}, got "
                            f"{_kind(value)}")
    return problems, given


def _seconds(value: object, positive: bool) -> bool:
    """Whether ``value`` is a finite number of seconds (not a boolean), > 0 where ``positive``, else >= 0."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(seconds := float(value)):
        return False
    return seconds > 0 if positive else seconds >= 0


def _kind(value: object) -> str:
    """A wrong value as a problem shows it: itself when short (numbers, strings, bytes), else its type."""
    text = repr(value)
    return text if isinstance(value, numbers.Number | str | bytes) and len(text) <= 40 else \
        f"a {type(value).__name__}"


def _load(system: Any, overrides: tuple[str, ...]) -> tuple[str | None, Any]:
    """Where the system came from (for the messages) and the validated ``SystemFile``."""
    from .config import SystemFile, load_system, parse_system

    if isinstance(system, Mapping):
        # an SSP it names, like its sources, is relative to the working directory
        return None, SystemFile(parse_system(copy.deepcopy(dict(system)), overrides))
    if isinstance(system, str | os.PathLike):
        return os.fspath(system), load_system(system, overrides)
    raise ConfigError(f"system: expected a path to a system file or a dict, got {type(system).__name__}")


def _run(system: Any, out: Path, transport: str, source: str | None, wait: float, timeout: float,
         keep: bool) -> Result:
    from .runtime.launch import Where, run_system

    where = Where("memory" if transport == "memory" else "embedded", wait=wait, timeout=timeout)
    co, summary = run_system(system, out, where, source=source)
    return _result(out, co.plan if co is not None else None, summary, out if keep else None)


def _result(out: Path, plan: Any, summary: RunSummary, kept: Path | None) -> Result:
    """Read ``out/results.csv`` into arrays, grouped by the run's plan."""
    import numpy as np

    from .runtime.results import read_results

    path = out / "results.csv"
    if path.is_file():
        header, rows = read_results(path)
    else:  # ended before its first row
        header, rows = plan.columns(), []
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    arrays = []
    for j in range(len(header)):
        column = data[:, j].copy()
        column.setflags(write=False)
        arrays.append(column)
    # the groups by position (the header's order), so that no name can be taken for another's
    nb, nc = len(plan.boundary), len(plan.constraints)
    at = {"z": 1, "s": 1 + nb, "g": 1 + nb + nc}

    def group(start: int, names: Sequence[str]) -> Mapping[str, np.ndarray]:
        return MappingProxyType({name: arrays[start + i] for i, name in enumerate(names)})

    return Result(t=arrays[0], columns=MappingProxyType(dict(zip(header, arrays, strict=True))),
                  z=group(at["z"], list(plan.boundary)), s=group(at["s"], list(plan.constraints)),
                  g=group(at["g"], list(plan.constraints)),
                  outputs=group(1 + nb + 2 * nc, list(plan.outputs)), summary=summary, out=kept)

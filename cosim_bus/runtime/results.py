"""Results on disk: ``results.csv`` written row by row as steps complete, and ``summary.json``.

Every completed step is on disk before the next one starts (each row is flushed), so a run that
diverges, fails or is killed keeps what it computed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ResultsError

__all__ = ["ResultsWriter", "RunSummary", "write_summary", "read_results", "PLOT_FILES", "STEP_PLOT", "Claim",
           "claim_folder", "LOCK_FILE"]

#: the plots a run directory holds beside results.csv and summary.json (drawn by cosim_bus.plotting)
PLOT_FILES = ("z.png", "s.png", "g.png", "outputs.png")
#: ... and under error control the step size over time, the steps redone marked
STEP_PLOT = "dt.png"


class ResultsWriter:
    """Appends rows of floats to a CSV file with a fixed header, each row on disk before the next (one write
    each, whole or not at all: a write the disk cannot take is taken back to the last whole row).

    Raises
    ------
    ResultsError
        When the file cannot be created or a row cannot be written (the disk full, the folder gone); the
        rows before it are kept.
    """

    def __init__(self, path: Path, columns: Sequence[str], keep: int | None = None) -> None:
        self.path = path
        self.columns = list(columns)
        self.rows = 0
        self.last_t = 0.0  # the time of the last row written
        self.size = 0  # bytes of whole rows (and the header) in the file
        header = (",".join(self.columns) + "\n").encode()
        self._fd: int | None
        if keep is not None:  # a resumed run: the file's header and first ``keep`` rows stay, the rest goes
            self._fd = self._reopen(header, keep)
            return
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise ResultsError(f"cannot create {path}: {exc.strerror or exc}") from None
        self._put(header, "its header")

    def _reopen(self, header: bytes, keep: int) -> int:
        try:
            data = self.path.read_bytes()
        except OSError as exc:
            raise ResultsError(f"cannot read {self.path} to resume it: {exc.strerror or exc}") from None
        lines = data.split(b"\n")
        if not data.startswith(header) or len(lines) < keep + 2:
            raise ResultsError(f"{self.path} does not hold the header and the {keep} rows of the run to resume")
        self.size = sum(len(line) + 1 for line in lines[: keep + 1])
        self.rows = keep
        self.last_t = float(lines[keep].split(b",")[0]) if keep else 0.0
        fd = os.open(self.path, os.O_WRONLY)
        os.ftruncate(fd, self.size)
        os.lseek(fd, self.size, os.SEEK_SET)
        return fd

    def _put(self, data: bytes, what: str) -> None:
        assert self._fd is not None
        done = 0
        try:
            while done < len(data):
                done += os.write(self._fd, data[done:])
        except OSError as exc:
            try:
                os.ftruncate(self._fd, self.size)  # no torn row: back to the last whole one
            except OSError:
                pass
            kept = f"the {self.rows} rows before it are kept" if self.rows else "no row was kept"
            raise ResultsError(f"cannot write {what} to {self.path}: {exc.strerror or exc}; {kept}") from None
        self.size += len(data)

    def write(self, row: Sequence[float]) -> None:
        """Write one row (floats in header order), at full precision (repr round-trips exactly)."""
        if len(row) != len(self.columns):
            raise ValueError(f"row has {len(row)} values for {len(self.columns)} columns")
        self._put((",".join(map(repr, row)) + "\n").encode(), f"row {self.rows} (t = {float(row[0]):.6g} s)")
        self.rows += 1
        self.last_t = float(row[0])

    def close(self) -> None:
        """Sync and close; ``rows`` is then the rows the file holds. A signal that stops a run (raised as
        KeyboardInterrupt between two statements) may land after a row was written and before it was
        counted: the file is what was kept, so it is counted again (each row is one write: whole or not at
        all)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.fsync(fd)
        except OSError:
            pass  # what could be written is in the file; a sync that fails changes nothing of it
        finally:
            os.close(fd)
        try:
            with open(self.path, "rb") as f:
                self.rows = max(sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1, 0)
        except OSError:
            pass


def read_results(path: Path) -> tuple[list[str], list[list[float]]]:
    """Header and rows of a results.csv (standard library only)."""
    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
        rows = [[float(v) for v in line.split(",")] for line in f if line.strip()]
    return header, rows


def _clean(value: Any) -> Any:
    """JSON has no NaN: non-finite floats become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


@dataclass
class RunSummary(Mapping[str, Any]):
    """What ``summary.json`` holds, as attributes (``summary.status``) and, read-only, by key
    (``summary["status"]``, ``"status" in summary``, ``summary.keys()``, ``dict(summary)``): the keys are
    those of ``summary.json``, in its order, and each value is the attribute's (a NaN where the file has
    null)."""

    status: str  # completed | diverged | failed
    message: str
    run_id: str
    transport: str
    steps: int  # completed steps
    steps_planned: int
    dt: float
    t_end: float  # as configured
    t_reached: float
    max_abs_g: float
    max_abs_s: float
    late_max_abs_g: float  # over t >= t_end / 2
    late_max_abs_s: float
    converged: bool  # completed, and late max |g| and |s| below tol
    tol: float
    final_z: dict[str, float]
    index: dict[str, int]
    wall_s: float
    loop_s: float
    steps_per_s: float
    round_trips: int
    round_trips_per_step: float
    window_fallbacks: int = 0  # round trips of exact z-queries made because a window did not serve
    coupling: str = "hold"  # how z varied over a step: hold, extrapolate or iterate
    coupling_order: int = 0  # the degree of z's polynomial over a step (0: held)
    coupling_passes_per_step: float = 1.0  # subsystem step evaluations per macro step, repeats counted
    coupling_unconverged_steps: int = 0  # iterate: steps kept after coupling_max_passes without settling
    coupling_startup_passes: int = 0  # iterate: passes of the first step over parts of it (in passes per step)
    coupling_max_defect: float = 0.0  # largest |z_(k+1) - z the subsystems were given at t_(k+1)|
    queries: int = 0  # bus queries sent (a batch to one process serving several subsystems counts one)
    queries_per_step: float = 0.0
    batches: dict[str, list[str]] = field(default_factory=dict)  # subsystems whose requests went in one query
    interruptions: list[dict[str, Any]] = field(default_factory=list)  # router losses the run rode out
    diagnosis: str = ""  # for a run that diverged or did not converge: which parameter to change
    steps_accepted: int = 0  # macro steps kept (a step redone at another length counts once)
    steps_rejected: int = 0  # macro steps redone at another length (none with a fixed step)
    steps_over_tolerance: int = 0  # prediction only (a subsystem cannot redo a step): steps kept over tol
    rejections: list[dict[str, Any]] = field(default_factory=list)  # the first 1,000 redone: t, dt, estimate
    dt_smallest: float = math.nan  # the lengths of the steps kept, s
    dt_largest: float = math.nan
    dt_median: float = math.nan
    estimator: str = "defect"  # how the steps' error was estimated: doubling or defect
    #: what the estimate is of: "outputs" (of the outputs and boundary variables: the sum of the kept steps'
    #: local estimates, in the values' units, the largest of them) or "inputs" (the defect of a held or
    #: extrapolated coupling: the largest mean error over a step of what the subsystems were given)
    error_estimate_of: str = "outputs"
    error_estimate_max: float = math.nan
    error_estimate_final: float = math.nan  # at t_reached (of inputs: the last step's)
    output_interval: float | None = None  # a row every so many s (None: a row per step)
    failed_step: int | None = None
    subsystem: str | None = None
    units: dict[str, str] = field(default_factory=dict)  # results column -> unit, where the ports declare one
    config: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        if key not in _KEYS:
            raise KeyError(f"summary.json has no key {key!r}; its keys are {', '.join(_KEYS)}")
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(_KEYS)

    def __len__(self) -> int:
        return len(_KEYS)

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key in _KEYS


#: the keys of summary.json (the fields of RunSummary, in their order)
_KEYS: dict[str, None] = dict.fromkeys(f.name for f in fields(RunSummary))


def write_summary(path: Path, summary: RunSummary) -> None:
    """Write ``summary.json`` atomically (a reader never sees half a file; a write that fails leaves the file
    as it was and no temporary file behind).

    Raises
    ------
    ResultsError
        When the folder cannot take it (the disk full, read-only, gone).
    """
    tmp = path.with_suffix(".json.tmp")
    try:
        tmp.write_text(json.dumps(_clean(asdict(summary)), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise ResultsError(f"cannot write {path}: {exc.strerror or exc}") from None


#: in a results folder, the file a run holds locked while it writes there
LOCK_FILE = ".cosim-lock"


class Claim:
    """One writer per results folder: an exclusive lock on ``FOLDER/.cosim-lock`` (flock), held while a run
    writes there and released when it ends, its process included (a killed run leaves no stale lock). The
    lock file says who holds it (pid, host, command, when)."""

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the descriptor releases the lock

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim_folder(out: Path, argument: str = "--out", elsewhere: bool = False) -> Claim:
    """Take the results folder ``out`` for one run (made if missing). Held by another run, it is refused, or
    with ``elsewhere`` the next free sibling is taken (``out-2``, ``out-3``, ...; :attr:`Claim.path` says
    which).

    Raises
    ------
    ConfigError
        Naming ``argument`` (the option or argument that gave the folder): it is a file, cannot be made or
        written, or another run writes there (its pid and command).
    """
    import fcntl
    import socket
    import sys
    import time

    for i in range(1, 1000 if elsewhere else 2):
        folder = out if i == 1 else out.with_name(f"{out.name}-{i}")
        if folder.exists() and not folder.is_dir():
            if elsewhere:
                continue
            raise ConfigError(f"{argument} {out}: is a file, not a folder; give a folder for the results")
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ConfigError(f"{argument} {folder}: cannot be written ({exc.strerror or exc}); give a folder "
                              "you can write") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _holder(fd)
            os.close(fd)
            if elsewhere:
                continue
            raise ConfigError(f"{argument} {folder}: another run is writing there ({holder}); give another "
                              f"{argument}, or wait for it to end") from None
        note = {"pid": os.getpid(), "host": socket.gethostname(), "command": " ".join(sys.argv)[:500],
                "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        try:
            os.ftruncate(fd, 0)
            os.write(fd, (json.dumps(note) + "\n").encode())
        except OSError:
            pass  # the lock is what counts; the note only names its holder
        return Claim(folder, fd)
    raise ConfigError(f"{argument} {out}: it and its next 998 siblings are being written by other runs")


def _holder(fd: int) -> str:
    """Who holds a results folder, from its lock file's note."""
    try:
        note = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return (f"pid {note.get('pid')} on {note.get('host')} since {note.get('since')}: "
                f"{note.get('command', '')[:200]}")
    except (OSError, ValueError, AttributeError):
        return "its lock file names no holder"

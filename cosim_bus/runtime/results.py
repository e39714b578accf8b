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

__all__ = ["ResultsWriter", "RunSummary", "write_summary", "read_results", "PLOT_FILES", "STEP_PLOT"]

#: the plots a run directory holds beside results.csv and summary.json (drawn by cosim_bus.plotting)
PLOT_FILES = ("z.png", "s.png", "g.png", "outputs.png")
#: ... and under error control the step size over time, the steps redone marked
STEP_PLOT = "dt.png"


class ResultsWriter:
    """Appends rows of floats to a CSV file with a fixed header, flushing each row."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        self._f = open(path, "w", encoding="utf-8", newline="\n")
        self._f.write(",".join(self.columns) + "\n")
        self._f.flush()
        self.rows = 0
        self.last_t = 0.0  # the time of the last row written

    def write(self, row: Sequence[float]) -> None:
        """Write one row (floats in header order), at full precision (repr round-trips exactly)."""
        if len(row) != len(self.columns):
            raise ValueError(f"row has {len(row)} values for {len(self.columns)} columns")
        self._f.write(",".join(map(repr, row)) + "\n")
        self._f.flush()
        self.rows += 1
        self.last_t = float(row[0])

    def close(self) -> None:
        """Flush, sync and close; ``rows`` is then the rows the file holds. A signal that stops a run (raised
        as KeyboardInterrupt between two statements) may land after a row was handed to the file and before
        it was counted: the file is what was kept, so it is counted again (a buffered write of one line is
        whole or not at all)."""
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            with open(self.path, "rb") as f:
                self.rows = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) - 1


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
    """Write ``summary.json`` atomically (a reader never sees half a file)."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_clean(asdict(summary)), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)

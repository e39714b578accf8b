"""Every Zenoh key expression of cosim-bus, built here and nowhere else.

All keys live under ``cosim/<run>/``, so concurrent runs on one router never mix::

    cosim/<run>/sub/<name>/describe     queryable of subsystem <name>: DescribeRequest
    cosim/<run>/sub/<name>/step         queryable: StepRequest
    cosim/<run>/sub/<name>/top          queryable: TopRequest (z-queries)
    cosim/<run>/sub/<name>/restore      queryable: RestoreRequest (resume after a restart)
    cosim/<run>/sub/<name>/batch        queryable of a process serving several subsystems, <name> the first:
                                        the step or top requests of all of them in one query
    cosim/<run>/sub/<name>/alive        liveliness token while the service runs
    cosim/<run>/sub/<name>/out          publication: the subsystem's step reply, once per step
    cosim/<run>/bcc/status              publication: run status (JSON), on every change and every 0.5 s
    cosim/<run>/bcc/row                 publication: each results row (JSON) as it is written
    cosim/<run>/bcc/alive               liveliness token of the coordinator
    cosim/<run>/ctl/stop                publication: services of the run stop when they receive it
"""

from __future__ import annotations

import re

__all__ = ["ROOT", "PHASES", "BATCHED", "check_segment", "sub_key", "sub_batch", "sub_alive", "sub_alive_all",
           "sub_out", "bcc_key", "ctl_stop", "run_prefix", "name_from_alive"]

ROOT = "cosim"
#: The queryables of a subsystem service.
PHASES = ("describe", "step", "top", "restore")
#: The phases whose requests a process serving several subsystems takes in one query.
BATCHED = ("step", "top")
_SEGMENT = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_segment(value: str, what: str) -> str:
    """A run id or subsystem name usable as one key segment (no '/', '*', '$', '#', '?')."""
    if not _SEGMENT.fullmatch(value):
        raise ValueError(f"{what} {value!r} may hold only letters, digits, '_' and '-' (1 to 64)")
    return value


def run_prefix(run: str) -> str:
    return f"{ROOT}/{check_segment(run, 'run id')}"


def sub_key(run: str, name: str, phase: str) -> str:
    """Queryable key of subsystem ``name`` for ``phase`` in :data:`PHASES`."""
    if phase not in PHASES:
        raise ValueError(f"unknown phase {phase!r}")
    return f"{run_prefix(run)}/sub/{check_segment(name, 'subsystem name')}/{phase}"


def sub_batch(run: str, name: str) -> str:
    """Batch queryable of the process whose first subsystem is ``name``."""
    return f"{run_prefix(run)}/sub/{check_segment(name, 'subsystem name')}/batch"


def sub_alive(run: str, name: str) -> str:
    return f"{run_prefix(run)}/sub/{check_segment(name, 'subsystem name')}/alive"


def sub_alive_all(run: str) -> str:
    return f"{run_prefix(run)}/sub/*/alive"


def name_from_alive(key: str) -> str:
    """The subsystem name in a liveliness key ``cosim/<run>/sub/<name>/alive``."""
    parts = str(key).split("/")
    return parts[3] if len(parts) == 5 and parts[2] == "sub" and parts[4] == "alive" else ""


def sub_out(run: str, name: str) -> str:
    return f"{run_prefix(run)}/sub/{check_segment(name, 'subsystem name')}/out"


def bcc_key(run: str, what: str) -> str:
    """Coordinator key: ``status``, ``row`` or ``alive``."""
    if what not in ("status", "row", "alive"):
        raise ValueError(f"unknown coordinator key {what!r}")
    return f"{run_prefix(run)}/bcc/{what}"


def ctl_stop(run: str) -> str:
    return f"{run_prefix(run)}/ctl/stop"

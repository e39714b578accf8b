"""Signals that end a process: SIGTERM and SIGHUP stop a run as Ctrl-C does (:class:`StopSignals`), a
long-running command stops on any of them (:func:`on_stop_signals`), and a service ends with its parent
(:func:`die_with_parent`). No zenoh here: a run in this process needs these too.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

from .results import RunSummary, write_summary

__all__ = ["Stopped", "StopSignals", "on_stop_signals", "die_with_parent"]


def _signals(*names: str) -> list[signal.Signals]:
    """The signals of these names this platform has (no SIGHUP on Windows)."""
    return [getattr(signal, n) for n in names if hasattr(signal, n)]


def on_stop_signals(handler: Callable[[int, Any], None]) -> None:
    """Call ``handler`` on SIGTERM, SIGINT and SIGHUP (a long-running command's ways of being told to stop).
    A SIGHUP ignored at start stays ignored: ``nohup cosim ...`` outlives its terminal."""
    for sig in _signals("SIGTERM", "SIGINT", "SIGHUP"):
        if sig != getattr(signal, "SIGHUP", None) or signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, handler)


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread: the run stops as on Ctrl-C (the coordinator keeps the
    completed steps and writes the summary), then the command exits with 128 + the signal number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"stopped by {self.name}")


class StopSignals:
    """While active (``with StopSignals() as signals:``, in the main thread), the first SIGTERM or SIGHUP
    raises :class:`Stopped`; later ones are only noted, so that the clean-up they started is not cut short.

    In a :meth:`held` section (a child being started and recorded, the children being reaped) the signal
    waits for the section's end. ``received`` names the first signal. A signal ignored when the run starts
    (``nohup``'s SIGHUP) stays ignored.
    """

    active: StopSignals | None = None

    def __init__(self) -> None:
        self.signum: int | None = None
        self._raised = False
        self._held = 0
        self._previous: dict[int, Any] = {}

    @property
    def received(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal's number (143 for SIGTERM, 129 for SIGHUP), as a shell reports a killed command."""
        return 128 + int(self.signum or 0)

    def __enter__(self) -> StopSignals:
        for sig in _signals("SIGTERM", "SIGHUP"):
            previous = signal.getsignal(sig)
            if previous is not signal.SIG_IGN:
                self._previous[sig] = signal.signal(sig, self._on_signal)
        StopSignals.active = self
        return self

    def __exit__(self, *exc: object) -> None:
        StopSignals.active = None
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        if not self._held:
            self._raise()

    def _raise(self) -> None:
        if self.signum is not None and not self._raised:
            self._raised = True
            raise Stopped(self.signum)

    @classmethod
    @contextmanager
    def held(cls) -> Iterator[None]:
        """A section no stop signal interrupts: it is acted on at the end (if no exception is on its way)."""
        me = cls.active
        if me is None:
            yield
            return
        me._held += 1
        try:
            yield
        finally:
            me._held -= 1
        if not me._held:
            me._raise()

    def note(self, summary: RunSummary, out_dir: Path) -> RunSummary:
        """The summary of a run that did not complete, saying which signal stopped it (rewritten on disk)."""
        name = self.received
        if name is None or summary.status == "completed" or summary.message.startswith(f"stopped by {name}"):
            return summary
        message = summary.message
        if message.startswith("interrupted"):  # the coordinator's words for a KeyboardInterrupt
            message = f"stopped by {name}{message[len('interrupted'):]}"
        else:  # it failed, e.g. because the same signal stopped its services too
            message = f"stopped by {name}: {message}"
        summary = replace(summary, message=message)
        write_summary(out_dir / "summary.json", summary)
        return summary


def die_with_parent(parent_pid: int) -> bool:
    """Have this process sent SIGTERM when its parent ``parent_pid`` ends, even by SIGKILL (Linux's
    parent-death signal, set through prctl). False if the parent has already gone (or is another process);
    elsewhere than on Linux, :func:`serve` also stops within half a second of its parent's end."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # no libc to ask: the parent pid is watched instead
            pass
    return os.getppid() == parent_pid  # after prctl: a parent that ended before it is seen here

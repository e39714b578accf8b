"""The exception tree of cosim-bus, in one place.

::

    CosimError                      root: catch this to catch everything cosim-bus raises
    ├── ConfigError                 the system file, a CLI argument or a subsystem's ports are wrong;
    │                               raised before step 0, lists every problem found
    ├── ProtocolError               a message could not be decoded, or is not allowed at this point
    ├── SubsystemError              a subsystem replied with an error or a value we cannot use
    │   └── SubsystemUnavailable    a subsystem did not reply (gone, hung, never started)
    ├── TransportError              the bus itself failed (no router, cannot open a session)
    ├── ResultsError                the results folder cannot be written (disk full, read-only, gone)
    └── NumericalError              the coordination cannot go on
        ├── SingularJacobianError   J = ds/dz is singular or not finite
        └── DivergenceError         |s| passed its bound, or s or z became non-finite
            └── NonFiniteOutputError  a subsystem returned NaN or an infinity

Configuration errors (``ConfigError``) are apart from run-time errors: the first means "fix the file and
start again", the others end a run with ``status`` failed or diverged and keep every completed step.

This module imports only the standard library, so the numerics can use it without pulling in anything.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = [
    "CosimError",
    "ConfigError",
    "ProtocolError",
    "SubsystemError",
    "SubsystemUnavailable",
    "TransportError",
    "ResultsError",
    "NumericalError",
    "SingularJacobianError",
    "DivergenceError",
    "NonFiniteOutputError",
]


class CosimError(Exception):
    """Root of every error cosim-bus raises."""


class ConfigError(CosimError):
    """The system description, a CLI argument or a subsystem description is wrong.

    Parameters
    ----------
    problems
        One line per problem, each naming the field (``coordinator.lambda``, ``subsystem.A.inputs.u``)
        and saying what to change.
    source
        The file the problems were found in, if any.
    """

    def __init__(self, problems: str | Iterable[str], source: str | None = None) -> None:
        self.problems: list[str] = [problems] if isinstance(problems, str) else list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            text = head + self.problems[0]
        else:
            text = head + f"{len(self.problems)} problems:\n" + "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(text)


class ProtocolError(CosimError):
    """A message could not be decoded, has the wrong schema, or is not allowed at this point."""

    def __init__(self, message: str, *, code: str = "bad_request") -> None:
        self.code = code
        super().__init__(message)


class SubsystemError(CosimError):
    """A subsystem replied with an error, or with values the coordinator cannot use."""

    def __init__(self, message: str, *, subsystem: str, step: int | None = None, code: str = "error") -> None:
        self.subsystem = subsystem
        self.step = step
        self.code = code
        super().__init__(message)


class SubsystemUnavailable(SubsystemError):
    """A subsystem did not reply: it is gone, hung, or was never started.

    ``missing`` maps each silent subsystem to why (``"timeout"``, ``"no_reply"``); ``replies`` holds the
    replies that did arrive in the same exchange, so a caller can retry only the silent ones.
    """

    def __init__(self, message: str, *, subsystem: str, step: int | None = None, code: str = "unavailable",
                 missing: dict[str, str] | None = None, replies: dict[str, bytes] | None = None) -> None:
        super().__init__(message, subsystem=subsystem, step=step, code=code)
        self.missing = dict(missing or {})
        self.replies = dict(replies or {})


class TransportError(CosimError):
    """The bus failed: no router reachable, the session could not be opened or was lost."""


class ResultsError(CosimError):
    """results.csv or summary.json could not be written (the disk is full, the folder read-only or gone).

    The rows written before are whole and kept: a row is written whole or not at all."""


class NumericalError(CosimError):
    """The coordination cannot go on at this step."""

    def __init__(self, message: str, *, step: int | None = None, subsystem: str | None = None) -> None:
        self.step = step
        self.subsystem = subsystem
        super().__init__(message)


class SingularJacobianError(NumericalError):
    """The Jacobian ds/dz is singular or not finite, so no Newton direction exists."""


class DivergenceError(NumericalError):
    """|s| passed its bound, or s or z became non-finite."""


class NonFiniteOutputError(DivergenceError):
    """A subsystem returned NaN or an infinity for an output, a derivative or y^(q)."""

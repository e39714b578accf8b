"""Variants of the paper's subsystem A for the coupling and window tests (named by path in the systems)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from cosim_bus import Description, Subsystem

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "services"))
from paper_a import SubsystemA


class HeldA(SubsystemA):
    """A whose supplier did not declare an input order: its inputs are held."""

    def describe(self) -> Description:
        return Description(inputs=["u"], outputs={"y": 2})


class NoCheckpointA(SubsystemA):
    """A that cannot save and restore its state."""

    save_state = Subsystem.save_state
    restore_state = Subsystem.restore_state


class RefusesRepeatsA(SubsystemA):
    """A that fails when a step from t >= 0.3 s is repeated."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._seen: set[float] = set()  # kept outside the saved state on purpose

    def step(self, t, dt, u) -> None:
        if t >= 0.3 - 1e-12 and t in self._seen:
            raise RuntimeError(f"cannot repeat the step from t = {t:g}")
        self._seen.add(t)
        super().step(t, dt, u)


class BoundedDomainA(SubsystemA):
    """A with fct(u) = -sqrt(2 - u): its model refuses any u > 2 (a root of a negative number)."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._fct = lambda u: -math.sqrt(2.0 - u)
        self._dfct = lambda u: 0.5 / math.sqrt(2.0 - u)


sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "services"))
from electric import CurrentSource  # noqa: E402


class NoCheckpointSource(CurrentSource):
    """The electric example's current source without checkpoints: a source that cannot repeat a step."""

    save_state = Subsystem.save_state
    restore_state = Subsystem.restore_state

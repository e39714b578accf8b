"""The paper's subsystem A, slowed down so that a test can act while a run is under way, or made to end its
process in the middle of a run."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "services"))

from paper_a import SubsystemA

from cosim_bus import Subsystem


class SlowA(SubsystemA):
    """SubsystemA whose every step takes at least ``delay`` seconds; it keeps no checkpoints."""

    save_state = Subsystem.save_state
    restore_state = Subsystem.restore_state

    def __init__(self, delay: float = 0.01, **parameters: Any) -> None:
        super().__init__(**parameters)
        self.delay = float(delay)

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        time.sleep(self.delay)
        super().step(t, dt, u)


class CheckpointedSlowA(SlowA):
    """SlowA that can save and restore its state, so that a restarted service can resume a run."""

    def save_state(self) -> bytes:
        return self._x.tobytes()

    def restore_state(self, data: bytes) -> None:
        import numpy as np

        self._x = np.frombuffer(data, dtype=float).copy()


class ExitingA(SlowA):
    """SlowA whose process ends with exit code 3 at its first step at or after ``exit_at`` seconds."""

    def __init__(self, exit_at: float = 1.0, **parameters: Any) -> None:
        super().__init__(**parameters)
        self.exit_at = float(exit_at)

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        if t >= self.exit_at:
            print(f"ExitingA: giving up at t = {t:g}", file=sys.stderr, flush=True)
            os._exit(3)
        super().step(t, dt, u)

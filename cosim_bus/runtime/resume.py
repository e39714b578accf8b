"""A coordinator that can resume: its state after every step kept, on disk beside the services' checkpoints.

A run over Zenoh whose subsystems all keep checkpoints writes ``state/coordinator.ckpt`` in its results
folder after every step it keeps (atomically: a reader finds the last whole one): the stepper's state (z, y,
s, g, the derivatives and top values, the divergence monitor's history), the coupling form's past values,
the z-query windows' widths, the running maxima of the summary, the run id and the system it runs. If the
coordinator dies (``kill -9``, a crash, a lost machine), ``cosim run SYSTEM --out DIR --resume`` (or ``cosim
coordinate ... --resume``) reads it, starts the services again on the same run id and state folder, restores
each to the same step from its own checkpoint, and goes on: the rows are those of an uninterrupted run.

The file is read by a restricted unpickler: plain values and numpy arrays, nothing else (a file planted in a
results folder cannot run code through it).
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["CHECKPOINT", "FORMAT", "write_checkpoint", "read_checkpoint"]

#: the coordinator's checkpoint, in the run's state folder
CHECKPOINT = "coordinator.ckpt"
#: the layout of what it holds (a checkpoint of another layout is refused)
FORMAT = 1

_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("builtins", "slice"), ("builtins", "frozenset"), ("builtins", "set"),
}


class _Restricted(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED:
            raise pickle.UnpicklingError(f"{module}.{name} is not part of a coordinator's checkpoint")
        return super().find_class(module, name)


def write_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (the last whole checkpoint is what a reader finds)."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump({"format": FORMAT, **state}, f, protocol=4)
    os.replace(tmp, path)


def read_checkpoint(folder: Path, argument: str = "--resume") -> dict[str, Any]:
    """The coordinator's checkpoint of the run in the results folder ``folder``.

    Raises
    ------
    ConfigError
        Naming ``argument``: there is none (the run ended, was not over Zenoh, or a subsystem keeps no
        checkpoints), or it cannot be read.
    """
    path = folder / "state" / CHECKPOINT
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{argument}: {folder} holds no coordinator checkpoint ({path}): only a run over Zenoh "
                          "with a fixed step, whose subsystems all keep checkpoints, can be resumed, and only "
                          "while it has not ended (a run that ends removes its checkpoints)") from None
    except OSError as exc:
        raise ConfigError(f"{argument}: cannot read {path}: {exc.strerror or exc}") from None
    try:
        state = _Restricted(io.BytesIO(data)).load()
    except Exception as exc:  # any damage: a truncated file, another layout, a planted object
        raise ConfigError(f"{argument}: {path} is not a coordinator checkpoint this version can read ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ConfigError(f"{argument}: {path} is a checkpoint of another layout; resume it with the cosim-bus "
                          "version that wrote it")
    return state

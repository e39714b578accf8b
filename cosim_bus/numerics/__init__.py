"""Pure numerics of the Boundary Condition Coordinator: numpy and the standard library only.

No I/O, no transport, no configuration parsing: a test checks that importing this package loads no
zenoh, msgpack or pydantic.
"""

from .control import (
    UpdateResult,
    fd_steps,
    multirate_update,
    multirate_update_scalar,
    newton_direction,
    saturate,
)
from .sliding import ConstraintMaps, build_constraint_maps, dae_index, derivative_offsets, sliding_weights

__all__ = [
    "ConstraintMaps",
    "UpdateResult",
    "build_constraint_maps",
    "dae_index",
    "derivative_offsets",
    "fd_steps",
    "multirate_update",
    "multirate_update_scalar",
    "newton_direction",
    "saturate",
    "sliding_weights",
]

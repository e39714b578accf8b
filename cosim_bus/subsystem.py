"""The subsystem contract: the one class a supplier subclasses.

A supplier keeps their model and state private. They subclass :class:`Subsystem`, implement four
methods, and run it with ``cosim serve path/to/file.py:Class`` (or hand the file to an integrator, who
names it in a system file). Nothing but the values these methods return ever leaves the process.

Rules
-----
1. **Parameters are constructor keywords.** ``__init__`` takes only keyword parameters with defaults;
   the system file's ``[subsystem.parameters]`` table is passed to it. An unknown key is refused before
   the run starts. Raise ``ValueError`` with a clear message for a bad value.
2. **describe() is fixed for the instance.** It returns the input ports, the output ports and, for every
   output, its *relative order* q: the first time derivative of the output that depends on the inputs.
   An output that depends on an input directly has q = 0.
3. **step(t, dt, u) advances the state from t to t + dt** with every input in ``u`` held constant over the
   step, using any integrator the supplier likes. It is called once per macro step, in order, with
   t = k dt. It returns nothing.
4. **derivatives() returns y, y', ..., y^(q-1) for every output** at the current state: a list of q floats
   per output name (empty for q = 0). These must not depend on the inputs.
5. **top(u) returns y^(q) for every output** at the current state for the trial inputs ``u``, without
   changing the state (a "z-query"). It is called many times per step; it must be deterministic.
6. **top_jacobian(u) is optional**: ``{output: {input: d y^(q) / d u}}`` at the current state. When it is
   not overridden the coordinator uses central differences of ``top``.
7. **Values are plain finite floats.** A NaN or an infinity in any returned value stops the run with a
   message naming the subsystem, the output and the step.
8. **No globals, no I/O in the hot path.** Two instances of the class must not share state; the service
   may create a fresh instance for every run.
9. **save_state() / restore_state(data) are optional**: bytes that capture the whole state, and their
   inverse. A subsystem that offers them can be restarted mid-run: its service keeps checkpoints on its
   own disk (``cosim serve --state-dir DIR``; they never cross the bus) and the coordinator resumes the
   run from the last completed step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

__all__ = ["Input", "Output", "Description", "Subsystem", "derivative_name"]


def derivative_name(name: str, k: int) -> str:
    """y, y', y'', y^(3), ... for output ``name``."""
    return name + ("'" * k if k < 3 else f"^({k})")


@dataclass(frozen=True)
class Input:
    """An input port. ``unit`` is informative only."""

    name: str
    unit: str = ""


@dataclass(frozen=True)
class Output:
    """An output port and its relative order q with respect to the inputs."""

    name: str
    order: int
    unit: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.order, int) or self.order < 0:
            raise ValueError(f"output {self.name!r}: relative order must be an int >= 0, got {self.order!r}")


@dataclass(frozen=True)
class Description:
    """Ports of a subsystem.

    ``inputs`` may be given as names or :class:`Input`; ``outputs`` as ``{name: order}`` or a sequence of
    :class:`Output`. They are normalised to tuples.
    """

    inputs: tuple[Input, ...] = field(default=())
    outputs: tuple[Output, ...] = field(default=())

    def __init__(
        self,
        inputs: Sequence[str | Input] = (),
        outputs: Mapping[str, int] | Sequence[Output] = (),
    ) -> None:
        ins = tuple(i if isinstance(i, Input) else Input(str(i)) for i in inputs)
        if isinstance(outputs, Mapping):
            outs = tuple(Output(str(k), v) for k, v in outputs.items())
        else:
            outs = tuple(outputs)
        names = [p.name for p in ins] + [p.name for p in outs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"port names must be unique, repeated: {', '.join(dup)}")
        object.__setattr__(self, "inputs", ins)
        object.__setattr__(self, "outputs", outs)


class Subsystem:
    """Base class of a supplier's simulator. See the module docstring for the numbered rules."""

    def describe(self) -> Description:
        """Ports and relative orders (rule 2)."""
        raise NotImplementedError(f"{type(self).__name__} must implement describe()")

    def step(self, t: float, dt: float, u: Mapping[str, float]) -> None:
        """Advance the state from t to t + dt with inputs ``u`` held (rule 3)."""
        raise NotImplementedError(f"{type(self).__name__} must implement step()")

    def derivatives(self) -> Mapping[str, Sequence[float]]:
        """``{output: [y, y', ..., y^(q-1)]}`` at the current state (rule 4)."""
        raise NotImplementedError(f"{type(self).__name__} must implement derivatives()")

    def top(self, u: Mapping[str, float]) -> Mapping[str, float]:
        """``{output: y^(q)}`` at the current state for trial inputs ``u`` (rule 5)."""
        raise NotImplementedError(f"{type(self).__name__} must implement top()")

    def top_jacobian(self, u: Mapping[str, float]) -> Mapping[str, Mapping[str, float]]:
        """Optional: ``{output: {input: d y^(q) / d u}}`` (rule 6)."""
        raise NotImplementedError

    def save_state(self) -> bytes:
        """Optional: the whole state as bytes (rule 9)."""
        raise NotImplementedError

    def restore_state(self, data: bytes) -> None:
        """Optional: set the state from :meth:`save_state`'s bytes (rule 9)."""
        raise NotImplementedError

    @classmethod
    def offers_jacobian(cls) -> bool:
        """True when the class overrides :meth:`top_jacobian`."""
        return cls.top_jacobian is not Subsystem.top_jacobian

    @classmethod
    def offers_checkpoints(cls) -> bool:
        """True when the class overrides both :meth:`save_state` and :meth:`restore_state`."""
        return cls.save_state is not Subsystem.save_state and cls.restore_state is not Subsystem.restore_state

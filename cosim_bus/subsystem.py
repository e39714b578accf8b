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
3. **step(t, dt, u) advances the state from t to t + dt**, using any integrator the supplier likes. It is
   called once per macro step, in order, with t = k dt (or again from a checkpoint, rule 9). It returns
   nothing. ``u`` is an :class:`Inputs`: a mapping of the inputs' values at t, held over the step; a class
   that declares ``input_order`` p >= 1 in its description may receive the inputs as polynomials over the
   step instead, and reads them at its integrator's stage times with ``u.at(tau)`` (which gives the held
   values when the inputs are held, so one code path serves both).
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
   run from the last completed step. They also let the coordinator repeat a step from the state before
   it (``coupling = "iterate"``); that state is kept in the service's memory.
10. **input_order is optional**: ``Description(..., input_order=p)`` says that ``step`` reads its inputs
    with ``u.at(tau)`` at its integrator's stage times, so they may be polynomials of degree up to p over
    the step (``coupling = "extrapolate"`` or ``"iterate"``); 0, the default, means held.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field

__all__ = ["Input", "Output", "Description", "Inputs", "Subsystem", "derivative_name", "MAX_INPUT_ORDER"]

#: The highest input order a subsystem may declare (the degree of the inputs' polynomials over a step).
MAX_INPUT_ORDER = 4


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
    input_order: int = 0

    def __init__(
        self,
        inputs: Sequence[str | Input] = (),
        outputs: Mapping[str, int] | Sequence[Output] = (),
        input_order: int = 0,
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
        if isinstance(input_order, bool) or not isinstance(input_order, int) or \
                not 0 <= input_order <= MAX_INPUT_ORDER:
            raise ValueError(f"input_order must be an int from 0 (inputs held) to {MAX_INPUT_ORDER}, "
                             f"got {input_order!r}")
        object.__setattr__(self, "inputs", ins)
        object.__setattr__(self, "outputs", outs)
        object.__setattr__(self, "input_order", input_order)


class Inputs(Mapping[str, float]):
    """The inputs of one macro step from t: their values at t, and how they go on over the step.

    As a mapping it gives the values at t (``u["v"]``), which is all a class that holds its inputs needs.
    :meth:`at` gives the values at any time tau of the step, from the Taylor polynomial

        u(tau) = u(t) + u'(t) (tau - t) + u''(t) (tau - t)^2 / 2 + ...

    whose derivatives the coordinator sends when the class declares ``input_order`` >= 1 (rule 10); with
    no derivatives, :meth:`at` returns the held values. Call it at the integrator's stage times.

    Parameters
    ----------
    values
        ``{input: value at t}``.
    t
        Start of the step, s.
    derivatives
        ``derivatives[j - 1][input]`` = d^j u / dt^j at t, for j = 1..p.
    """

    __slots__ = ("_names", "_rows", "_t", "_values")

    def __init__(self, values: Mapping[str, float], t: float = 0.0,
                 derivatives: Sequence[Mapping[str, float]] = ()) -> None:
        self._values = values if type(values) is dict else dict(values)  # a service's own dict: not copied
        self._t = float(t)
        self._names = tuple(self._values)
        # Taylor coefficients u^(j) / j! per input, highest order last; empty when held
        self._rows = tuple(tuple(float(d[n]) / math.factorial(j) for n in self._names)
                           for j, d in enumerate(derivatives, start=1))

    @property
    def order(self) -> int:
        """The degree of the polynomials (0: held)."""
        return len(self._rows)

    @property
    def t(self) -> float:
        """Start of the step, s."""
        return self._t

    def derivative(self, name: str, j: int) -> float:
        """d^j u / dt^j of input ``name`` at t (0 beyond the order)."""
        if j == 0:
            return self._values[name]
        if j > len(self._rows):
            return 0.0
        return self._rows[j - 1][self._names.index(name)] * math.factorial(j)

    def at(self, tau: float) -> Mapping[str, float]:
        """``{input: u(tau)}``: the inputs at time ``tau`` of the step (the values at t when held)."""
        if not self._rows:
            return self._values
        h = tau - self._t
        out = {}
        for i, name in enumerate(self._names):
            acc = 0.0
            for row in reversed(self._rows):  # Horner on the Taylor coefficients
                acc = (acc + row[i]) * h
            out[name] = self._values[name] + acc
        return out

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Inputs({self._values!r}, t={self._t!r}, order={self.order})"


class Subsystem:
    """Base class of a supplier's simulator. See the module docstring for the numbered rules."""

    def describe(self) -> Description:
        """Ports and relative orders (rule 2)."""
        raise NotImplementedError(f"{type(self).__name__} must implement describe()")

    def step(self, t: float, dt: float, u: Inputs) -> None:
        """Advance the state from t to t + dt; ``u`` holds the inputs over the step (rule 3)."""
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

"""The settings the runtime uses: a validated system resolved once into frozen plain dataclasses.

:func:`resolve` turns a :class:`~.schema.SystemConfig` (pydantic, as the file says it) into :class:`Settings`:
numbers, names and tuples, every derived value computed here once (the number of steps, each input's
terms, the affine link of a name such as ``u = "z"``), nothing of pydantic. Below the configuration layer
nothing reads the file's models: the coordinator, the coupling and z-query forms, the junction expansion
and the plan take these.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .schema import InputLink, SystemConfig

__all__ = ["Settings", "Run", "CoordinatorParams", "Link", "Subsystem", "Boundary", "Constraint", "Bond", "Junction",
           "resolve", "SystemFile"]


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class Run:
    """``[run]``: the macro time grid."""

    dt: float
    t_end: float
    tol: float
    steps: int  # the macro steps to t_end: t_end / dt, one more where it is not a whole number
    rtol: float = 0.0  # error control (``adaptive``): the tolerances, the bounds of the step
    atol: float = 0.0
    dt_min: float = 0.0
    dt_max: float = math.inf
    adaptive: bool = False
    estimator: str = ""  # under error control: "doubling", "defect", or "" (doubling where every subsystem can)
    output_interval: float = 0.0  # a row every so many s (0: every step)

    def step_end(self, k: int) -> float:
        """The time step k ends at: (k + 1) dt, and t_end for the last step (which lands on it)."""
        return self.t_end if k + 1 >= self.steps else (k + 1) * self.dt

    def step_length(self, k: int) -> float:
        """How long step k is: dt, and what is left to t_end for the last step."""
        return self.t_end - k * self.dt if k + 1 >= self.steps and not self.whole else self.dt

    @property
    def every(self) -> int:
        """With a fixed step: the steps between two rows of results.csv (1: every step)."""
        return max(1, round(self.output_interval / self.dt)) if self.output_interval else 1

    def output_time(self, i: int) -> float:
        """The i-th output time (``output_interval`` apart; t_end for the last)."""
        return min(i * self.output_interval, self.t_end)

    @property
    def whole(self) -> bool:
        """t_end is a whole number of steps (the last step is as long as the others)."""
        return abs(self.steps * self.dt - self.t_end) <= 1e-9 * max(1.0, self.t_end)


@dataclass(frozen=True)
class CoordinatorParams:
    """``[coordinator]``: the sliding-mode control law, the z-query form and the coupling form."""

    lam: float
    n: int
    eps0: float
    fd_step: float
    zquery: str
    window_tol: float
    window_max_samples: int
    window_growth: float
    jacobian: str
    s_limit: float
    diverge_window: int
    diverge_growth: float
    coupling: str
    coupling_order: int
    coupling_tol: float
    coupling_max_passes: int


@dataclass(frozen=True)
class Link:
    """What feeds one input: ``offset + sum(gain * source)`` over its terms (a boundary variable ``z`` or an
    output ``B.y``)."""

    terms: tuple[tuple[str, float], ...]
    offset: float = 0.0


@dataclass(frozen=True)
class Subsystem:
    """``[[subsystem]]``: where it comes from, its parameters (sent as given) and what feeds its inputs."""

    name: str
    source: str
    parameters: Mapping[str, Any]
    inputs: Mapping[str, Link]
    orders: Mapping[str, int]


@dataclass(frozen=True)
class Boundary:
    """``[[boundary]]``: a boundary variable, its initial value and unit."""

    name: str
    initial: float  # z at t = 0 (where ``consistent``: the guess the coordinator starts its solve from, 0)
    unit: str = ""
    consistent: bool = False  # solved for s(x_0, z_0) = 0 before step 0


@dataclass(frozen=True)
class Constraint:
    """``[[constraint]]``: g = b0 + sum B y + sum C z = 0."""

    name: str
    b0: float
    outputs: Mapping[str, float]
    boundary: Mapping[str, float]


@dataclass(frozen=True)
class Bond:
    """``[[junction.bond]]``: the ports of one subsystem on a junction."""

    subsystem: str
    effort: str | None
    flow: str | None
    displacement: str | None
    momentum: str | None
    sign: int
    initial: float | None


@dataclass(frozen=True)
class Junction:
    """``[[junction]]``: a common-effort or common-flow junction joining two or more bonds."""

    name: str
    kind: str
    initial: float | None
    eliminate: bool
    bonds: tuple[Bond, ...]


@dataclass(frozen=True)
class Settings:
    """A whole system, resolved. ``dump`` is the system as summary.json records it (the file's keys)."""

    title: str
    run: Run
    coordinator: CoordinatorParams
    subsystems: tuple[Subsystem, ...]
    boundaries: tuple[Boundary, ...]
    constraints: tuple[Constraint, ...]
    junctions: tuple[Junction, ...] = ()
    dump: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def subsystem(self, name: str) -> Subsystem:
        return next(s for s in self.subsystems if s.name == name)

    def replace(self, **changes: Any) -> Settings:
        """A copy with ``changes`` (as the junction expansion writes the junctions out)."""
        return dataclasses.replace(self, **changes)


def _link(link: str | InputLink) -> Link:
    if isinstance(link, str):
        return Link(((link, 1.0),))
    return Link(tuple(link.terms()), float(link.offset))


def _run(config: SystemConfig) -> Run:
    r = config.run
    every = r.output_interval or 0.0
    if not r.adaptive:
        return Run(dt=r.dt, t_end=r.t_end, tol=r.tol, steps=r.steps, output_interval=every)
    rtol = r.rtol if r.rtol is not None else 0.0  # atol alone: absolute only
    atol = r.atol if r.atol is not None else 1e-6  # rtol alone: 1e-6 absolute where the values pass 0
    # extrapolation lost stability above lambda / 2, iteration about lambda (docs/algorithm.md, "Coupling")
    bound = {"extrapolate": config.coordinator.lam / 2, "iterate": config.coordinator.lam}.get(
        config.coordinator.coupling, r.t_end)
    return Run(dt=r.dt, t_end=r.t_end, tol=r.tol, steps=r.steps, rtol=rtol, atol=atol,
               dt_min=r.dt_min if r.dt_min is not None else r.dt * 1e-10,
               dt_max=r.dt_max if r.dt_max is not None else bound, adaptive=True, estimator=r.estimator or "",
               output_interval=every)


def resolve(config: SystemConfig) -> Settings:
    """The :class:`Settings` of a validated system."""
    c = config.coordinator
    return Settings(
        title=config.title,
        run=_run(config),
        coordinator=CoordinatorParams(
            lam=c.lam, n=c.n, eps0=c.eps0, fd_step=c.fd_step, zquery=c.zquery, window_tol=c.window_tol,
            window_max_samples=c.window_max_samples, window_growth=c.window_growth, jacobian=c.jacobian,
            s_limit=c.s_limit, diverge_window=c.diverge_window, diverge_growth=c.diverge_growth, coupling=c.coupling,
            coupling_order=c.coupling_order, coupling_tol=c.coupling_tol, coupling_max_passes=c.coupling_max_passes),
        subsystems=tuple(Subsystem(name=s.name, source=s.source, parameters=s.parameters,
                                   inputs=_frozen({port: _link(v) for port, v in s.inputs.items()}),
                                   orders=_frozen(s.orders)) for s in config.subsystems),
        boundaries=tuple(Boundary(b.name, 0.0, b.unit, consistent=True) if b.initial == "consistent" else
                         Boundary(b.name, float(b.initial), b.unit) for b in config.boundaries),
        constraints=tuple(Constraint(k.name, k.b0, _frozen(k.outputs), _frozen(k.boundary))
                          for k in config.constraints),
        junctions=tuple(Junction(j.name, j.kind, j.initial, j.eliminate,
                                 tuple(Bond(b.subsystem, b.effort, b.flow, b.displacement, b.momentum, b.sign,
                                            b.initial) for b in j.bonds)) for j in config.junctions),
        dump=config.model_dump(mode="json", by_alias=True),
    )


@dataclass(frozen=True)
class SystemFile:
    """A validated system and where it came from (relative ``source`` paths resolve against it)."""

    config: SystemConfig
    path: Path | None = None

    @property
    def base_dir(self) -> Path:
        return self.path.parent if self.path is not None else Path.cwd()

    @functools.cached_property
    def settings(self) -> Settings:
        """The system resolved into the frozen settings the runtime uses (once)."""
        return resolve(self.config)

"""The schema of a system file: one pydantic model per table, validated once at the edge.

The tables are strict: a value has the type its key names, as TOML writes it (``dt = "0.1"`` is a string, not
a number; ``n = true`` a boolean, not an integer), and only an integer may stand for a float (``t_end = 10``).
``--set`` values are TOML too (``--set run.dt=0.1`` is a number).

The bounds of what a file may hold (:data:`MAX_FILE_BYTES`, :data:`MAX_DEPTH`, :data:`MAX_PARAMETER_VALUES`)
are stated here, where the fields that describe them are; :mod:`.reading` and :mod:`.values` enforce them.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pydantic_core import PydanticCustomError

from ..protocol.codec import MAX_MESSAGE_BYTES

__all__ = [
    "RunSettings",
    "CoordinatorSettings",
    "InputLink",
    "SubsystemSpec",
    "BoundarySpec",
    "ConstraintSpec",
    "BondSpec",
    "JunctionSpec",
    "SystemConfig",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_PARAMETER_VALUES",
    "ARRAY_TABLES",
    "TABLES",
]

#: The largest system file read: the wire limit of one message (16 MiB).
MAX_FILE_BYTES = MAX_MESSAGE_BYTES
#: The most levels of arrays and inline tables a value may nest (a vector: 1, a matrix: 2).
MAX_DEPTH = 32
#: The most values (numbers, strings, booleans) in one subsystem's parameters, all of them together.
MAX_PARAMETER_VALUES = 100_000

Name = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_-]{0,63}$",
                            description="letters, digits, '_' and '-', starting with a letter or '_'")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Table(BaseModel):
    # strict: a TOML value keeps its type (a string is not a number, a boolean not an integer)
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, strict=True)


class RunSettings(_Table):
    """``[run]``: the macro time grid."""

    dt: Positive = Field(description="macro step, s")
    t_end: Positive = Field(description="end time, s (where it is not a multiple of dt, the last step is shorter "
                            "and lands on it)")
    tol: Positive = Field(1e-2, description="|s| and |g| below this on the second half count as converged")
    rtol: Positive | None = Field(None, description="relative tolerance of the recorded outputs and boundary "
                                  "variables: with rtol or atol the macro step varies (dt is the first), each step "
                                  "checked by step doubling and redone shorter where its error estimate exceeds "
                                  "atol + rtol |value| over the run")
    atol: Positive | None = Field(None, description="absolute tolerance, in the values' units (rtol alone: atol = "
                                  "1e-6; atol alone: rtol = 0)")
    dt_min: Positive | None = Field(None, description="the smallest step (default dt / 1e10): a step that cannot "
                                    "meet the tolerance there ends the run as failed")
    dt_max: Positive | None = Field(None, description="the largest step (default: t_end; lambda / 2 for coupling = "
                                    "\"extrapolate\" and lambda for \"iterate\", where longer steps were unstable)")
    estimator: Literal["doubling", "defect"] | None = Field(
        None, description="how a step's error is estimated under error control: doubling (the step against its "
        "two half steps, from the subsystems' checkpoints; the default where every subsystem keeps them) or "
        "defect (no extra pass: iterate compares its first and last pass, extrapolate and hold the inputs' "
        "polynomial with the value the step settles on; the default, predicting the next step only, where a "
        "subsystem keeps no checkpoints)")
    output_interval: Positive | None = Field(
        None, description="write a row of results.csv every output_interval s (and at t_end), the steps landing "
        "on those times; with a fixed step a multiple of dt. Without it, a row per step")

    @property
    def adaptive(self) -> bool:
        """The macro step varies under error control."""
        return self.rtol is not None or self.atol is not None

    @property
    def steps(self) -> int:
        """The macro steps to t_end: a t_end within 1e-9 (relative) of a multiple of dt is that multiple;
        otherwise one more, shorter step lands on it."""
        ratio = self.t_end / self.dt
        whole = round(ratio)
        return int(whole) if abs(ratio - whole) <= 1e-9 * max(1.0, ratio) and whole >= 1 else math.ceil(ratio)


class CoordinatorSettings(_Table):
    """``[coordinator]``: the sliding-mode control law."""

    lam: Positive = Field(0.5, alias="lambda", description="sliding-surface time constant lambda, s")
    n: int = Field(1, ge=1, le=100_000, description="fast iterations per step (1: single-rate)")
    eps0: Positive = Field(1.0, description="saturation threshold on each z update")
    fd_step: float = Field(1e-6, gt=0, lt=1, description="relative central-difference step for J")
    zquery: Literal["window", "exact"] = Field(
        "window", description="window: each step reply carries y^(q) over the reachable window of z as a "
        "Chebyshev series and the coordinator iterates locally; exact: one round trip per fast iteration")
    window_tol: float = Field(1e-10, gt=0, lt=1, description="accepted relative error of the window series")
    window_max_samples: int = Field(129, ge=2, le=4096, description="most samples of y^(q) per window")
    window_growth: float = Field(4.0, ge=1, allow_inf_nan=False,
                                 description="window half-width: this many times the largest recent |dz|")
    jacobian: Literal["auto", "fd"] = Field(
        "auto", description="auto: analytic dy^(q)/du where a subsystem offers it; fd: always differences")
    s_limit: Positive = Field(1e6, description="|s| above this stops the run as diverged")
    diverge_window: int = Field(10, ge=2, le=10_000,
                                description="|s| rising at each of this many steps in a row ...")
    diverge_growth: float = Field(100.0, gt=1, allow_inf_nan=False,
                                  description="... by this factor overall stops the run as diverged")
    coupling: Literal["hold", "extrapolate", "iterate"] = Field(
        "hold", description="how z varies over a step: hold (held, the paper's scheme, first order); extrapolate "
        "(the polynomial through the last z's, one pass); iterate (through the last z's and the step's own end "
        "value, the step repeated from the subsystems' checkpoints until that value settles)")
    coupling_order: int = Field(1, ge=1, le=4, description="degree of the polynomial of z over a step "
                                "(extrapolate and iterate)")
    coupling_tol: float = Field(1e-9, gt=0, lt=1, description="iterate: the step is repeated until z at its end "
                                "moves less than this, relative to max(1, |z|)")
    coupling_max_passes: int = Field(12, ge=2, le=64, description="iterate: the most passes of one step (the "
                                     "last is kept, and counted in the summary, when they do not settle); the "
                                     "first step's start-up (coupling_order >= 2) takes at most as many sweeps of "
                                     "coupling_order passes")


class InputLink(_Table):
    """An input fed by an affine combination: offset + sum(gain_k * source_k)."""

    from_: str | list[str] = Field(alias="from", description="boundary variable 'z' or output 'B.y'")
    gain: Finite | list[Finite] = 1.0
    offset: Finite = 0.0

    def terms(self) -> list[tuple[str, float]]:
        sources = [self.from_] if isinstance(self.from_, str) else list(self.from_)
        gains = [self.gain] * len(sources) if isinstance(self.gain, float | int) else list(self.gain)
        return list(zip(sources, (float(g) for g in gains)))


class SubsystemSpec(_Table):
    """``[[subsystem]]``: where a subsystem comes from, its parameters and what feeds its inputs."""

    name: Name
    source: str = Field(description="'path/to/file.py:Class' or 'path/to/part.fmu' (relative to this file), or "
                                    "'module:Class'")
    parameters: dict[str, Any] = Field(
        default_factory=dict, description="keyword arguments of the subsystem's class, sent to it in the "
        "describe request: strings, booleans, 64-bit integers, finite numbers (never nan or inf), and arrays "
        f"and tables of these; nested at most {MAX_DEPTH} levels deep, at most {MAX_PARAMETER_VALUES:,} "
        "values in all")
    inputs: dict[str, str | InputLink] = Field(default_factory=dict)
    orders: dict[str, Annotated[int, Field(ge=0)]] = Field(
        default_factory=dict, description="relative orders the integrator expects, {output = q}: checked "
        "against the subsystem's own description before step 0")

    def links(self) -> dict[str, InputLink]:
        return {k: (InputLink.model_validate({"from": v}) if isinstance(v, str) else v) for k, v in self.inputs.items()}


class BoundarySpec(_Table):
    """``[[boundary]]``: a boundary variable owned by the coordinator, and its initial value."""

    name: Name
    initial: Finite | Literal["consistent"] = Field(
        0.0, description="z at t = 0; \"consistent\": the coordinator solves s(x_0, z_0) = 0 for it before step 0 "
        "(by z-queries at the initial state, nothing stepped): with a consistent initial state, the z that makes "
        "the constraints' highest derivative vanish")
    unit: str = ""


class ConstraintSpec(_Table):
    """``[[constraint]]``: g = b0 + sum B y + sum C z = 0."""

    name: Name
    b0: Finite = 0.0
    outputs: dict[str, Finite] = Field(default_factory=dict, description="{'A.y' = coefficient}")
    boundary: dict[str, Finite] = Field(default_factory=dict, description="{z = coefficient}")


class BondSpec(_Table):
    """``[[junction.bond]]``: the ports of one subsystem on a junction; causality comes from its description."""

    subsystem: Name
    effort: Name | None = Field(None, description="port carrying the effort (voltage, pressure, force)")
    flow: Name | None = Field(None, description="port carrying the flow (current, mass flow, velocity)")
    displacement: Name | None = Field(
        None, description="common-flow junction: an output with the time integral of the flow (a position); "
        "when every flow provider names one, their equality rows compare displacements (drift-free)")
    momentum: Name | None = Field(
        None, description="common-effort junction: an output with the time integral of the effort")
    sign: Literal[1, -1] = Field(
        1, description="1: the summed variable (flow at a common-effort junction, effort at a common-flow "
        "one) is counted into this element; -1: the port counts it out of the element")
    initial: Finite | None = Field(
        None, description="initial value of this element's summed input when it becomes a boundary variable "
        "(vector conflict)")

    @field_validator("sign", mode="before")
    @classmethod
    def _integer_sign(cls, value: Any) -> Any:
        """A literal matches by equality, which ``true`` and ``1.0`` pass: the sign is the integer 1 or -1."""
        if type(value) is not int:
            raise PydanticCustomError("int_type", "expected the integer 1 or -1")
        return value


class JunctionSpec(_Table):
    """``[[junction]]``: a common-effort (0) or common-flow (1) junction joining two or more bonds."""

    name: Name
    kind: Literal["common-effort", "common-flow"] = Field(
        description="common-effort (0-junction: efforts equal, flows sum to zero) or common-flow "
        "(1-junction: flows equal, efforts sum to zero)")
    initial: Finite | None = Field(
        None, description="initial value of the common variable when no bond outputs it (scalar conflict)")
    eliminate: bool = Field(
        False, description="vector conflict: solve the Kirchhoff row for the last provider's summed input "
        "(one boundary variable and one constraint fewer, the paper's Eq. 2)")
    bonds: list[BondSpec] = Field(alias="bond", min_length=2)


class SystemConfig(_Table):
    """A whole system file."""

    title: str = ""
    ssp: str = Field("", description="an SSP archive (relative to this file) whose FMU components and connections "
                                     "become subsystems and input links (cosim_bus.config.ssp)")
    run: RunSettings
    coordinator: CoordinatorSettings = CoordinatorSettings()
    subsystems: list[SubsystemSpec] = Field(alias="subsystem", min_length=1)
    boundaries: list[BoundarySpec] = Field(default_factory=list, alias="boundary")
    constraints: list[ConstraintSpec] = Field(default_factory=list, alias="constraint")
    junctions: list[JunctionSpec] = Field(default_factory=list, alias="junction")

    def subsystem(self, name: str) -> SubsystemSpec:
        return next(s for s in self.subsystems if s.name == name)


#: The array tables ([[subsystem]], ...): their entries are chosen by name.
ARRAY_TABLES = {"subsystem", "boundary", "constraint", "junction"}
#: The model of each table, by its key ("" for the file as a whole).
TABLES: dict[str, type[BaseModel]] = {
    "": SystemConfig, "run": RunSettings, "coordinator": CoordinatorSettings,
    "subsystem": SubsystemSpec, "boundary": BoundarySpec, "constraint": ConstraintSpec,
    "junction": JunctionSpec, "bond": BondSpec,
}

"""Wire messages between the coordinator and the subsystem services (pydantic, frozen, ``extra=forbid``).

Every message carries a ``kind`` tag, the ``protocol`` version and the ``run_id``. Numbers are float64;
vectors are lists of numbers and matrices lists of rows (the one rule for arrays, see ``codec``).

Exchange, per run (docs/algorithm.md §4, Table 1)::

    coordinator                           subsystem service
    DescribeRequest(parameters)   ───▶    creates the model, state x_0
                                  ◀───    DescribeReply(ports, orders, y..y^(q-1) at x_0)
    TopRequest(state=0, points)   ───▶    y^(q)(x_0, u) at each point
                                  ◀───    TopReply
    StepRequest(step=k, inputs,   ───▶    steps x_k -> x_{k+1}; y^(q)(x_{k+1}, u) at each point,
                points | window)  ◀───    or over the window; StepReply(y..y^(q-1) at x_{k+1}, top values
                                          or WindowFit)
    TopRequest(state=k+1, points) ───▶    (n fast iterations of the coordinator)
                                  ◀───    TopReply
    any request                   ◀───    ErrorReply(code, message) when it cannot be served
    BatchRequest(phase, requests) ───▶    a process serving several subsystems: the step or top requests
                                  ◀───    of all of them in one query; BatchReply(replies)
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..subsystem import MAX_INPUT_ORDER  # the most input derivatives a step request carries

__all__ = [
    "PROTOCOL_VERSION",
    "RunId",
    "PortInfo",
    "OutputInfo",
    "Capabilities",
    "DescribeRequest",
    "DescribeReply",
    "StepRequest",
    "StepReply",
    "WindowSpec",
    "WindowFit",
    "TopRequest",
    "TopReply",
    "RestoreRequest",
    "RestoreReply",
    "ErrorReply",
    "BatchRequest",
    "BatchReply",
    "Request",
    "Reply",
    "Message",
]

#: Version of the wire protocol; the handshake refuses a subsystem speaking another one.
PROTOCOL_VERSION = 2

RunId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
#: A subsystem's (or a run's table entry's) name, and a port's: also what modelling tools write
#: (``heater.port.T``, ``outputs[1]``, ``der(x)``), without spaces, double quotes or commas.
NAME_RE = r"[A-Za-z_][A-Za-z0-9_-]{0,63}"
PORT_NAME_RE = r"[A-Za-z_][A-Za-z0-9_.\[\]()':-]{0,127}"
Name = Annotated[str, Field(pattern=f"^{NAME_RE}$")]
PortName = Annotated[str, Field(pattern=f"^{PORT_NAME_RE}$")]
Vector = list[float]
Matrix = list[list[float]]
#: Limits that keep one message from exhausting a service (points per query, values per vector).
MAX_POINTS = 4096
MAX_PORTS = 4096
#: The most passes of one step (``coupling = "iterate"`` repeats a step from its checkpoint).
MAX_ATTEMPTS = 64


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    protocol: int = PROTOCOL_VERSION
    run_id: RunId


class PortInfo(BaseModel):
    """An input port as the subsystem describes it."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: PortName
    unit: str = ""


class OutputInfo(BaseModel):
    """An output port and its relative order q."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: PortName
    order: Annotated[int, Field(ge=0, le=64)]
    unit: str = ""


class Capabilities(BaseModel):
    """Optional parts of the contract a subsystem offers."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    jacobian: bool = False
    checkpoints: bool = False  # the service keeps checkpoints and answers RestoreRequest
    repeat: bool = False  # the class can save and restore its state: a step can be repeated from memory
    input_order: Annotated[int, Field(ge=0, le=MAX_INPUT_ORDER)] = 0  # inputs as polynomials up to this degree
    # the supplier's extraction budget (cosim serve --max-queries-per-step, --max-window), None: unlimited
    max_queries_per_step: Annotated[int, Field(ge=1)] | None = None
    max_window: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = None


class DescribeRequest(_Message):
    """Create (or re-create) the model with ``parameters`` and describe it; resets the step count to 0."""

    kind: Literal["describe"] = "describe"
    subsystem: Name
    parameters: dict[str, Any] = Field(default_factory=dict)


class DescribeReply(_Message):
    """Ports, relative orders, and y..y^(q-1) of every output at x_0 (``initial``, one list per output)."""

    kind: Literal["description"] = "description"
    subsystem: Name
    inputs: Annotated[list[PortInfo], Field(max_length=MAX_PORTS)]
    outputs: Annotated[list[OutputInfo], Field(max_length=MAX_PORTS)]
    capabilities: Capabilities = Capabilities()
    initial: Matrix
    software: str = ""
    # Set when one process serves several subsystems: the first of them, whose batch queryable takes the
    # step and top requests of all of them in one query (``keys.sub_batch``).
    batch: Name | None = None

    @model_validator(mode="after")
    def _initial_fits_the_outputs(self) -> DescribeReply:
        """``initial`` holds y..y^(q-1) of each output: one row per output, q values in it."""
        want = [o.order for o in self.outputs]
        if [len(row) for row in self.initial] != want:
            raise ValueError(f"initial must hold one row per output with q values each (lengths {want}), got "
                             f"lengths {[len(row) for row in self.initial]}")
        return self


class WindowSpec(BaseModel):
    """Ask for y^(q) over a window of inputs: u(theta) = center + theta @ axes, theta in [-1, 1]^p.

    ``degree`` is where the fit's doubling of the degree starts (the coordinator passes the degree the last
    fit needed, so that a smooth y^(q) is fitted in one round of samples).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    center: Annotated[Vector, Field(max_length=MAX_PORTS)]
    axes: Annotated[Matrix, Field(min_length=1, max_length=8)]
    tol: Annotated[float, Field(gt=0, lt=1)]
    max_samples: Annotated[int, Field(ge=2, le=MAX_POINTS)]
    degree: Annotated[int, Field(ge=1, le=MAX_POINTS)] = 4


class WindowFit(BaseModel):
    """Tensor Chebyshev coefficients of y^(q) over the window, per output (C order, ``degree`` per axis).

    ``error`` is the estimate per output; ``converged`` says whether it met the tolerance.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    degree: Annotated[int, Field(ge=0)]
    coefficients: Vector
    error: Vector
    converged: bool
    samples: int


class StepRequest(_Message):
    """Advance from state ``step`` to ``step + 1`` with the inputs ``inputs`` at t.

    ``input_derivatives[j - 1]`` holds d^j u / dt^j at t (j = 1..p, p at most the subsystem's declared
    input order): the inputs over the step are their Taylor polynomial; none, the inputs are held.
    ``points`` (rows of inputs) ask for y^(q) at the new state right away, saving a round trip; with
    ``jacobian`` the reply also carries d y^(q)/d u at each point (if the subsystem offers it).

    ``repeatable`` asks the service to keep the state before the step in its memory; ``attempt`` > 0
    repeats the step from that state with other inputs (the passes of ``coupling = "iterate"``).
    """

    kind: Literal["step"] = "step"
    step: Annotated[int, Field(ge=0)]
    t: float
    dt: Annotated[float, Field(gt=0)]
    inputs: Annotated[Vector, Field(max_length=MAX_PORTS)]
    input_derivatives: Annotated[list[Annotated[Vector, Field(max_length=MAX_PORTS)]],
                                 Field(max_length=MAX_INPUT_ORDER)] = Field(default_factory=list)
    repeatable: bool = False
    attempt: Annotated[int, Field(ge=0, le=MAX_ATTEMPTS)] = 0
    points: Annotated[Matrix, Field(max_length=MAX_POINTS)] = Field(default_factory=list)
    jacobian: bool = False
    window: WindowSpec | None = None


class StepReply(_Message):
    """y..y^(q-1) of every output at the new state, and y^(q) at the requested points."""

    kind: Literal["stepped"] = "stepped"
    subsystem: Name
    step: int
    attempt: int = 0
    derivatives: Matrix
    top: Matrix = Field(default_factory=list)
    jacobian: list[Matrix] = Field(default_factory=list)
    window: WindowFit | None = None


class TopRequest(_Message):
    """A z-query: y^(q) at state ``state`` (steps completed) for each row of ``points``."""

    kind: Literal["top"] = "top"
    state: Annotated[int, Field(ge=0)]
    points: Annotated[Matrix, Field(min_length=1, max_length=MAX_POINTS)]
    jacobian: bool = False
    window: WindowSpec | None = None


class TopReply(_Message):
    """``top[i][j]`` = y_j^(q_j) at point i; ``jacobian[i][j][k]`` = d y_j^(q_j) / d u_k at point i."""

    kind: Literal["top_values"] = "top_values"
    subsystem: Name
    state: int
    top: Matrix
    jacobian: list[Matrix] = Field(default_factory=list)
    window: WindowFit | None = None


class RestoreRequest(_Message):
    """Go back to state ``state`` (steps completed) of this run from the service's own checkpoint."""

    kind: Literal["restore"] = "restore"
    state: Annotated[int, Field(ge=0)]


class RestoreReply(_Message):
    """The state is restored: y..y^(q-1) of every output there."""

    kind: Literal["restored"] = "restored"
    subsystem: Name
    state: int
    derivatives: Matrix


class ErrorReply(_Message):
    """A request that could not be served. ``code`` is machine-readable, ``message`` says what to do."""

    kind: Literal["error"] = "error"
    subsystem: str = ""
    step: int | None = None
    code: str
    message: str
    # An error may have to answer a request whose run id could not even be read.
    run_id: str = ""


class BatchRequest(_Message):
    """The step or top requests of several subsystems that one process serves, in one query.

    It goes to the batch queryable of the process (``keys.sub_batch`` of its first subsystem, named in each
    ``DescribeReply.batch``). Each entry is the encoded request the subsystem's own queryable would get, and
    is answered exactly as if it had come alone.
    """

    kind: Literal["batch"] = "batch"
    phase: Literal["step", "top"]
    requests: Annotated[dict[Name, bytes], Field(min_length=1, max_length=MAX_PORTS)]


class BatchReply(_Message):
    """The encoded reply of each subsystem of a :class:`BatchRequest` (an ``ErrorReply`` where refused)."""

    kind: Literal["batch_replies"] = "batch_replies"
    replies: Annotated[dict[Name, bytes], Field(max_length=MAX_PORTS)]


class RunStatus(_Message):
    """The coordinator's status, published for ``cosim watch`` when the run starts, as its steps go, and when it
    ends (``message``, ``late_max_abs_g`` and ``final_z`` then)."""

    kind: Literal["run_status"] = "run_status"
    status: Literal["running", "completed", "diverged", "failed", "stopped"]
    step: Annotated[int, Field(ge=0)]
    steps_planned: Annotated[int, Field(ge=0)]
    message: Annotated[str, Field(max_length=65536)] = ""
    late_max_abs_g: float | None = None
    final_z: Annotated[dict[Name, float | None], Field(max_length=MAX_PORTS)] | None = None


class RunRows(_Message):
    """Rows of results.csv as they are written (batched), for ``cosim watch``; None where a value is not
    finite."""

    kind: Literal["run_rows"] = "run_rows"
    columns: Annotated[list[Annotated[str, Field(max_length=256)]], Field(max_length=4 * MAX_PORTS)]
    rows: Annotated[list[Annotated[list[float | None], Field(max_length=4 * MAX_PORTS)]],
                    Field(max_length=MAX_POINTS)]


class Checkpoint(_Message):
    """What a service keeps on its own disk after a step (``cosim serve --state-dir``; never on the bus): the
    subsystem's saved state after ``state`` steps, and its reply to the step that led there (answered again
    to a retry after a restore)."""

    kind: Literal["checkpoint"] = "checkpoint"
    state: Annotated[int, Field(ge=0)]
    data: bytes
    reply: bytes | None = None
    attempt: Annotated[int, Field(ge=0, le=MAX_ATTEMPTS)] = 0


Request = Annotated[DescribeRequest | StepRequest | TopRequest | RestoreRequest | BatchRequest,
                    Field(discriminator="kind")]
Reply = Annotated[DescribeReply | StepReply | TopReply | RestoreReply | ErrorReply | BatchReply,
                  Field(discriminator="kind")]
Message = Annotated[
    DescribeRequest | StepRequest | TopRequest | RestoreRequest | BatchRequest | DescribeReply | StepReply
    | TopReply | RestoreReply | ErrorReply | BatchReply | RunStatus | RunRows | Checkpoint,
    Field(discriminator="kind"),
]

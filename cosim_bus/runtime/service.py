"""A subsystem service: request bytes in, reply bytes out, around one supplier class (no I/O here).

The same object answers the in-memory transport and the Zenoh queryables, so what is tested in memory
is what runs on the bus. It never raises: every failure becomes an :class:`ErrorReply` and the service
keeps serving.
"""

from __future__ import annotations

import contextlib
import logging
import math
import numbers
import os
import traceback
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from .._version import __version__
from ..errors import ProtocolError
from ..numerics.chebyshev import fit_adaptive
from ..protocol import (
    Capabilities,
    Checkpoint,
    DescribeReply,
    DescribeRequest,
    ErrorReply,
    OutputInfo,
    PortInfo,
    RestoreReply,
    RestoreRequest,
    StepReply,
    StepRequest,
    TopReply,
    TopRequest,
    WindowSpec,
    decode,
    encode,
    pack,
)
from ..protocol.batch import handle_batch
from ..protocol.messages import PROTOCOL_VERSION
from ..subsystem import Description, Inputs, Subsystem
from .loader import bind_parameters

__all__ = ["SubsystemService", "QueryBudget", "handle_batch"]  # handle_batch: from protocol.batch

log = logging.getLogger(__name__)


class _Refused(Exception):
    def __init__(self, code: str, message: str) -> None:
        self.code = code
        super().__init__(message)


def _finite(values: Sequence[float]) -> bool:
    return all(map(math.isfinite, values))


@dataclass(frozen=True)
class QueryBudget:
    """How much of y^(q) a supplier answers (``cosim serve --max-queries-per-step N --max-window W``).

    A z-query is one trial input at which y^(q) is evaluated for a reply: each row of ``points`` (in a step
    or a top request) counts one, and one more per input when the request also asks for the analytic
    Jacobian d y^(q)/du there (it tells as much as that many differences); a window counts the samples its
    fit takes. ``max_queries_per_step`` caps them per state (the state after step k, whichever requests ask);
    a window gets at most what is left, so it may come back not converged, and the coordinator then narrows
    it or asks exactly. The count is the run's: a second describe of the same run neither resets it nor may
    change the parameters (it is a resume), and a state whose count is no longer kept (more than a few
    steps back) counts as used up. ``max_window`` caps a window's half-width along each input (sum over
    its axes of |axis_i|), and also where trial inputs and window centres may lie: within that distance
    of the inputs of the step that led to the state (at state 0, of its first trial input), so that the
    budget samples y^(q) along the run's trajectory, not anywhere. An over-budget request is refused with
    code ``budget`` before anything is stepped or evaluated.
    """

    max_queries_per_step: int | None = None
    max_window: float | None = None

    def problems(self) -> list[str]:
        out = []
        if self.max_queries_per_step is not None and self.max_queries_per_step < 1:
            out.append(f"--max-queries-per-step {self.max_queries_per_step}: must be at least 1 (a step "
                       "needs y^(q) at one point at least)")
        if self.max_window is not None and not (math.isfinite(self.max_window) and self.max_window > 0):
            out.append(f"--max-window {self.max_window}: must be a positive number (a half-width in the "
                       "units of the inputs)")
        return out

    def describe(self) -> str:
        parts = []
        if self.max_queries_per_step is not None:
            parts.append(f"at most {self.max_queries_per_step} z-queries per step")
        if self.max_window is not None:
            parts.append(f"windows of half-width at most {self.max_window:g}")
        return ", ".join(parts) or "no budget"


class SubsystemService:
    """Serves one subsystem under the name ``name``.

    Parameters
    ----------
    factory
        The supplier's :class:`Subsystem` subclass; it is instantiated with the run's parameters on every
        describe request.
    name
        The subsystem's name in the system (``--name``).
    run_id
        The one run this service serves (a service on the bus answers its run's keys only); a request for
        another run, a describe included, is refused with ``wrong_run``. None: any run, each describe
        starting a new one (the in-memory transport).
    budget
        The supplier's cap on z-queries per step and on window widths.
    batch
        When one process serves several subsystems: the first of them, whose batch queryable also takes this
        one's step and top requests (told to the coordinator in the describe reply).
    workdir
        The working directory the class is instantiated in (relative paths among its parameters start
        there), for a service in the coordinator's own process; a ``cosim serve`` process is started there.
    """

    def __init__(self, factory: type[Subsystem], name: str, state_dir: Path | None = None, *,
                 run_id: str | None = None, budget: QueryBudget | None = None, batch: str | None = None,
                 workdir: Path | None = None) -> None:
        self.factory = factory
        self.workdir = workdir
        self.name = name
        self.batch = batch
        self.run_id = run_id
        self.budget = budget or QueryBudget()
        self._used: dict[tuple[str, int], int] = {}  # z-queries answered at each recent (run, state)
        self._kept_from: dict[str, int] = {}  # per run: the oldest state whose count is kept (older: used up)
        self._parameters: dict[str, dict[str, Any]] = {}  # per run: the parameters of its first describe
        self._anchor: dict[int, list[float]] = {}  # per recent state: the inputs trial inputs stay near
        self.refused_over_budget = 0
        self.refused_windows = 0  # window fits given up because the model refused a sample point
        # checkpoints after every step, on this machine only, when the class can save and restore its state
        self.can_repeat = factory.offers_checkpoints()  # save_state and restore_state: a step can be repeated
        self.has_jacobian = factory.offers_jacobian()  # read once, as can_repeat
        self.state_dir = state_dir if state_dir is not None and self.can_repeat else None
        if self.state_dir is not None:
            self.state_dir.mkdir(parents=True, exist_ok=True)
        self._sub: Subsystem | None = None
        self._run_id = ""
        self._inputs: list[str] = []
        self._outputs: list[str] = []
        self._orders: list[int] = []
        self._state = 0
        self._input_order = 0
        self._last_step: tuple[str, int, int, bytes] | None = None  # (run, step, attempt, encoded reply)
        # the states before the last two repeatable steps, by step: a repeat of step k restores the one before
        # it, also from two steps on (a step redone at another length after its two half steps)
        self._before: dict[int, bytes] = {}
        self.served = 0

    # -- entry point ---------------------------------------------------------------------------------
    def handle(self, payload: bytes, expect: str | None = None) -> bytes:
        """Answer one request. ``expect`` is the message kind the key it arrived on serves, if any."""
        self.served += 1
        run_id, step = "", None
        try:
            msg = decode(payload)
            run_id = getattr(msg, "run_id", "")
            step = msg.step if hasattr(msg, "step") else getattr(msg, "state", None)
            if expect is not None and msg.kind != expect:
                raise _Refused("wrong_kind", f"this key serves {expect!r} requests, got {msg.kind!r}")
            if msg.protocol != PROTOCOL_VERSION:
                raise _Refused(
                    "protocol",
                    f"protocol version {msg.protocol} is not supported; this service speaks "
                    f"{PROTOCOL_VERSION} (cosim-bus {__version__}): upgrade the older side",
                )
            if self.run_id is not None and run_id != self.run_id:
                raise _Refused("wrong_run", f"this service serves run {self.run_id!r} only, not {run_id!r}")
            if isinstance(msg, DescribeRequest):
                return self._describe(msg)
            if isinstance(msg, StepRequest):
                return self._step(msg)
            if isinstance(msg, TopRequest):
                return self._top(msg)
            if isinstance(msg, RestoreRequest):
                return self._restore(msg)
            raise _Refused("wrong_kind", f"a service answers requests, not {msg.kind!r} messages")
        except ProtocolError as exc:
            return self._error(run_id, step, exc.code, str(exc))
        except _Refused as exc:
            if exc.code == "budget":
                self.refused_over_budget += 1
            return self._error(run_id, step, exc.code, str(exc))
        except Exception as exc:  # the supplier's code failed: report it, keep serving
            log.exception("subsystem %s failed", self.name)
            return self._error(run_id, step, "subsystem_exception", self._raised(exc))

    def _raised(self, exc: BaseException) -> str:
        """What the supplier's code raised, and where: the innermost frame of its traceback (the whole
        traceback goes to this service's log)."""
        where = ""
        frames = traceback.extract_tb(exc.__traceback__)
        if frames:
            last = frames[-1]
            where = f" (at {last.filename}:{last.lineno}, in {last.name})"
        return f"{self.factory.__name__} raised {type(exc).__name__}: {exc}{where}"

    def _error(self, run_id: str, step: int | None, code: str, message: str) -> bytes:
        return encode(ErrorReply(run_id=run_id, subsystem=self.name, step=step, code=code, message=message))

    # -- describe ------------------------------------------------------------------------------------
    def _describe(self, req: DescribeRequest) -> bytes:
        if req.subsystem != self.name:
            raise _Refused("wrong_subsystem", f"this service is {self.name!r}, not {req.subsystem!r}")
        problems = bind_parameters(self.factory, req.parameters)
        if problems:
            raise _Refused("bad_parameters", "; ".join(problems))
        first = self._parameters.get(req.run_id)
        if first is not None and first != req.parameters and self.budget.max_queries_per_step is not None:
            raise _Refused("parameters_changed", f"run {req.run_id!r} was described with other parameters: a "
                                                 "run's parameters are fixed (a describe mid-run resumes it); "
                                                 "start a new run for other parameters")
        try:
            with contextlib.chdir(self.workdir) if self.workdir is not None else contextlib.nullcontext():
                sub = self.factory(**req.parameters)
        except (TypeError, ValueError) as exc:
            raise _Refused("bad_parameters", f"{self.factory.__name__}: {exc}") from exc
        desc = sub.describe()
        if not isinstance(desc, Description):
            raise _Refused("bad_description", f"{self.factory.__name__}.describe() must return a Description")
        self._sub, self._run_id, self._state, self._last_step, self._before = sub, req.run_id, 0, None, {}
        self._input_order = desc.input_order
        self._parameters.setdefault(req.run_id, dict(req.parameters))
        self._kept_from.setdefault(req.run_id, 0)
        self._anchor = {}  # the budget's counts are the run's and stay; where trial inputs may lie is asked anew
        if self.state_dir is not None and not self._checkpoint_path(req.run_id, 0).exists():
            self._checkpoint(sub, None)
        self._inputs = [p.name for p in desc.inputs]
        self._outputs = [p.name for p in desc.outputs]
        self._orders = [p.order for p in desc.outputs]
        reply = DescribeReply(
            run_id=req.run_id,
            subsystem=self.name,
            inputs=[PortInfo(name=p.name, unit=p.unit) for p in desc.inputs],
            outputs=[OutputInfo(name=p.name, order=p.order, unit=p.unit) for p in desc.outputs],
            capabilities=Capabilities(jacobian=self.factory.offers_jacobian(),
                                      checkpoints=self.state_dir is not None,
                                      repeat=self.can_repeat, input_order=desc.input_order,
                                      max_queries_per_step=self.budget.max_queries_per_step,
                                      max_window=self.budget.max_window),
            initial=self._derivatives(),
            software=f"cosim-bus {__version__}; {self.factory.__module__}.{self.factory.__qualname__}",
            batch=self.batch,
        )
        return encode(reply)

    # -- step ----------------------------------------------------------------------------------------
    def _check_run(self, run_id: str) -> Subsystem:
        if self._sub is None:
            raise _Refused("not_described", "no run is set up here: send a describe request first")
        if run_id != self._run_id:
            raise _Refused("wrong_run", f"this service serves run {self._run_id!r}, not {run_id!r}")
        return self._sub

    def _step(self, req: StepRequest) -> bytes:
        sub = self._check_run(req.run_id)
        if self._last_step is not None and self._last_step[:3] == (req.run_id, req.step, req.attempt):
            return self._last_step[3]  # a retried request: answer from cache, never step twice
        repeat = req.attempt > 0 and self._state - 2 <= req.step <= self._state - 1
        if repeat:
            if req.step not in self._before:
                raise _Refused("no_checkpoint", f"{self.name} cannot repeat step {req.step}: it kept no state from "
                                                "before it (the step's first pass must be sent repeatable)")
        elif req.step != self._state:
            raise _Refused("out_of_order", f"expected step {self._state}, got step {req.step}")
        if not (math.isfinite(req.t) and math.isfinite(req.dt)):
            raise _Refused("non_finite", f"t = {req.t!r} and dt = {req.dt!r} must both be finite")
        u = self._input_map(req.inputs, "inputs")
        if len(req.input_derivatives) > self._input_order:
            raise _Refused("input_order", f"the request carries {len(req.input_derivatives)} input derivatives; "
                                          f"{self.name} uses inputs of order {self._input_order} at most "
                                          "(its describe(): input_order)")
        rows = [self._input_map(d, f"input_derivatives[{j}]") for j, d in enumerate(req.input_derivatives)] \
            if req.input_derivatives else ()
        points = [self._input_map(p, f"points[{i}]") for i, p in enumerate(req.points)]
        if req.window is not None:
            self._check_window(req.window)
        if (req.repeatable or repeat) and not self.can_repeat:
            raise _Refused("no_checkpoints", f"{self.name} cannot repeat a step: its class cannot save and restore "
                                             "its state (save_state / restore_state)")
        samples = self._charge(req.step + 1, points, req.window, req.jacobian,  # before stepping: refused,
                               anchor=[float(v) for v in req.inputs])  # no step
        if repeat:
            sub.restore_state(self._before[req.step])
            self._state = req.step
            self._before = {s: b for s, b in self._before.items() if s <= req.step}
        elif req.repeatable:
            self._before = {s: b for s, b in self._before.items() if s >= req.step - 1}
            self._before[req.step] = sub.save_state()
        try:
            sub.step(float(req.t), float(req.dt), Inputs(u, req.t, rows))
        except Exception:
            if req.step in self._before and self._state == req.step:
                sub.restore_state(self._before[req.step])  # a failed pass leaves the state of the last step
            raise
        self._state += 1
        if self.budget.max_queries_per_step is not None or self.budget.max_window is not None:
            self._budget_moved_on(req)
        # The state has moved on: whatever happens now is the answer to this step, also for a retry.
        try:
            top, jac = self._evaluate(sub, points, req.jacobian)
            window = self._fit_window(sub, req.window, samples) if req.window is not None else None
            reply = pack(StepReply, run_id=req.run_id, subsystem=self.name, step=req.step, attempt=req.attempt,
                         derivatives=self._derivatives(), top=top, jacobian=jac, window=window)
        except _Refused as exc:
            reply = self._error(req.run_id, req.step, exc.code, str(exc))
        except Exception as exc:
            log.exception("subsystem %s failed after step %d", self.name, req.step)
            reply = self._error(req.run_id, req.step, "subsystem_exception", self._raised(exc))
        self._last_step = (req.run_id, req.step, req.attempt, reply)
        if self.state_dir is not None:
            self._checkpoint(sub, reply)
        return reply

    # -- checkpoints ---------------------------------------------------------------------------------
    def _checkpoint_path(self, run_id: str, state: int) -> Path:
        assert self.state_dir is not None
        return self.state_dir / f"{self.name}.{run_id}.{state}.ckpt"

    def _checkpoint(self, sub: Subsystem, reply: bytes | None) -> None:
        """Keep the state after the last step (and the reply to it) on disk; drop all but the last three."""
        path = self._checkpoint_path(self._run_id, self._state)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")  # this process's own (two may share the folder)
        attempt = self._last_step[2] if self._last_step is not None else 0
        tmp.write_bytes(encode(Checkpoint(run_id=self._run_id, state=self._state, data=sub.save_state(),
                                          reply=reply, attempt=attempt)))
        os.replace(tmp, path)
        old = self._checkpoint_path(self._run_id, self._state - 3)
        old.unlink(missing_ok=True)

    def _restore(self, req: RestoreRequest) -> bytes:
        sub = self._check_run(req.run_id)
        if self.state_dir is None:
            raise _Refused("no_checkpoints", f"{self.name} keeps no checkpoints: its class cannot save and restore "
                                             "its state, or the service was started without --state-dir")
        path = self._checkpoint_path(req.run_id, req.state)
        if not path.is_file():
            raise _Refused("no_checkpoint", f"{self.name} has no checkpoint of state {req.state} of run "
                                            f"{req.run_id!r} in {self.state_dir}")
        saved = _read_checkpoint(path)
        sub.restore_state(saved.data)
        self._state = req.state
        # the state before the last step, from which a repeat of it starts (coupling = "iterate"): the
        # checkpoint of the state before, written after the last pass of the step that led there
        before = self._checkpoint_path(req.run_id, req.state - 1)
        self._before = {req.state - 1: _read_checkpoint(before).data} if req.state > 0 and before.is_file() else {}
        self._last_step = (req.run_id, req.state - 1, saved.attempt, saved.reply) if saved.reply else None
        return encode(RestoreReply(run_id=req.run_id, subsystem=self.name, state=self._state,
                                   derivatives=self._derivatives()))

    # -- top (z-query) -------------------------------------------------------------------------------
    def _top(self, req: TopRequest) -> bytes:
        sub = self._check_run(req.run_id)
        if req.state != self._state:
            raise _Refused("wrong_state", f"the subsystem is at state {self._state}, not {req.state}")
        points = [self._input_map(p, f"points[{i}]") for i, p in enumerate(req.points)]
        if req.window is not None:
            self._check_window(req.window)
        samples = self._charge(self._state, points, req.window, req.jacobian)
        top, jac = self._evaluate(sub, points, req.jacobian)
        window = self._fit_window(sub, req.window, samples) if req.window is not None else None
        return pack(TopReply, run_id=req.run_id, subsystem=self.name, state=self._state, top=top, jacobian=jac,
                    window=window)

    # -- window form of the z-query -----------------------------------------------------------------
    def _check_window(self, spec: WindowSpec) -> None:
        n = len(self._inputs)
        if len(spec.center) != n or any(len(a) != n for a in spec.axes):
            raise _Refused("bad_size", f"the window's center and axes must hold {n} values each")
        if not (_finite(spec.center) and all(_finite(a) for a in spec.axes)):
            raise _Refused("non_finite", "the window holds a non-finite value")

    def _charge(self, state: int, points: list[dict[str, float]], window: WindowSpec | None, jacobian: bool = False,
                anchor: list[float] | None = None) -> int:
        """Count the z-queries of ``points`` (one each, and one per input more with an analytic Jacobian) and a
        window against the budget of ``state``, or refuse them; check that they lie near the inputs of the
        step that leads to ``state`` (``anchor``: those of a step request itself).

        Returns the most samples the window may take.
        """
        cap, widest = self.budget.max_queries_per_step, self.budget.max_window
        if window is not None and widest is not None:
            reach = np.sum(np.abs(np.asarray(window.axes, dtype=float)), axis=0)
            for name, half in zip(self._inputs, reach.tolist()):
                if half > widest * (1 + 1e-12):
                    raise _Refused("budget", f"the window reaches {half:.6g} from its center on input {name!r}; "
                                             f"{self.name} answers windows of half-width at most {widest:g} "
                                             "(its supplier's --max-window): make the coordinator's n * eps0 "
                                             f"at most {widest:g}")
        if widest is not None:
            self._near(state, points, window, widest, anchor)
        samples = window.max_samples if window is not None else 0
        if cap is None:
            return samples
        key = (self._run_id, state)
        kept_from = self._kept_from.get(self._run_id, 0)
        used = self._used.get(key, 0 if state >= kept_from else cap)
        per_point = 1 + (len(self._inputs) if jacobian and self.has_jacobian else 0)
        asked_count = len(points) * per_point
        least = 2 ** len(window.axes) if window is not None else 0  # the smallest grid of a window fit
        if used + asked_count + least > cap:
            asked = f"{len(points)} point{'s' if len(points) != 1 else ''}" + (
                f" with the Jacobian ({asked_count} z-queries)" if per_point > 1 else "") + (
                " and a window" if window is not None else "")
            if state < kept_from:
                raise _Refused("budget", f"z-query budget of state {state} used up: run {self._run_id!r} went past "
                                         f"it to state {kept_from + 4} before; {self.name} answers each state of a "
                                         "run within its budget once (its supplier's --max-queries-per-step): "
                                         "resume the run from its last checkpoint, or start the next run with "
                                         "another run id (--run)")
            raise _Refused("budget", f"z-query budget of state {state} used up: {self.name} answers at most "
                                     f"{cap} z-queries per step (its supplier's --max-queries-per-step; a trial "
                                     "point counts one, one more per input with the analytic Jacobian, a window "
                                     f"the samples its fit takes); {used} answered, this request asks for {asked}. "
                                     + self._over_budget_advice(state))
        self._used[key] = used + asked_count
        return min(samples, cap - used - asked_count)

    def _over_budget_advice(self, state: int) -> str:
        """What to change when the budget of ``state`` is used up: a repeated step (the coordinator's
        coupling = "iterate") spends it once per pass."""
        last = self._last_step
        if last is not None and last[0] == self._run_id and last[1] == state - 1 and last[2] > 0:
            return (f"The step to state {state} was repeated (pass {last[2] + 1}: the coordinator's coupling = "
                    "\"iterate\"), and every pass's z-queries count against the same step's budget: use "
                    "coordinator.coupling = \"extrapolate\", lower coordinator.n, or ask the supplier for a larger "
                    "budget")
        return "Lower coordinator.n or ask the supplier for a larger budget"

    def _budget_moved_on(self, req: StepRequest) -> None:
        """The budget's bookkeeping after a step: where the new state's trial inputs may lie, and the counts
        that are no longer kept (their states count as used up)."""
        if self.budget.max_window is not None:
            self._anchor[self._state] = [float(v) for v in req.inputs]
        kept = self._state - 4
        for old in [k for k in self._used if k[0] == self._run_id and k[1] < kept]:
            del self._used[old]
        for gone in [k for k in self._anchor if k < kept]:
            del self._anchor[gone]
        self._kept_from[self._run_id] = max(self._kept_from.get(self._run_id, 0), kept)

    def _near(self, state: int, points: list[dict[str, float]], window: WindowSpec | None, widest: float,
              anchor: list[float] | None) -> None:
        """Refuse trial inputs and window centres farther than ``widest`` from the inputs of the step that led
        to ``state`` (at state 0, from the first trial input asked there)."""
        rows = [[p[n] for n in self._inputs] for p in points] + ([list(window.center)] if window is not None else [])
        if not rows:
            return
        base = anchor if anchor is not None else self._anchor.setdefault(state, rows[0])
        for row in rows:
            for name, value, at in zip(self._inputs, row, base):
                if abs(value - at) > widest * (1 + 1e-9) + 4e-6 * max(1.0, abs(at)):  # and a difference stencil
                    raise _Refused("budget", f"the trial input {name} = {value:.6g} lies {abs(value - at):.6g} from "
                                             f"{at:.6g}, its value at the last step: {self.name} answers within "
                                             f"{widest:g} of it (its supplier's --max-window bounds where y^(q) "
                                             "is sampled, around the run's trajectory)")

    def _fit_window(self, sub: Subsystem, spec: WindowSpec, max_samples: int | None = None) -> dict[str, Any]:
        """The fields of the :class:`WindowFit` of y^(q) over the window ``spec`` (for ``pack``)."""
        center = np.asarray(spec.center, dtype=float)
        axes = np.asarray(spec.axes, dtype=float)
        names, outputs, top = self._inputs, self._outputs, sub.top

        def f(theta: np.ndarray) -> np.ndarray:
            rows = (center + theta @ axes).tolist()
            try:
                return np.array([[_number(got[o], "top()", o) for o in outputs]
                                 for got in (top(dict(zip(names, r))) for r in rows)])
            except (KeyError, TypeError):
                for r in rows:  # again, slowly, to name what is missing (top is pure, contract rule 5)
                    got = top(dict(zip(names, r)))
                    for o in outputs:
                        _number(_lookup(got, o, "top()"), "top()", o)
                raise

        try:
            fit = fit_adaptive(f, axes.shape[0], len(outputs), spec.tol,
                               spec.max_samples if max_samples is None else max_samples, start_degree=spec.degree)
        except _Refused:
            raise
        except Exception as exc:  # a sample point outside the model's domain (a root of a negative number, a
            # table's end): no series over this window; the coordinator narrows it or asks at its points exactly
            log.info("subsystem %s: no window fit (%s: %s); answered as not converged", self.name,
                     type(exc).__name__, exc)
            self.refused_windows += 1
            return {"degree": 0, "coefficients": [], "error": [], "converged": False, "samples": 0}
        if self.budget.max_queries_per_step is not None:
            key = (self._run_id, self._state)
            self._used[key] = self._used.get(key, 0) + fit.samples
        return {"degree": fit.degree, "coefficients": fit.coeffs.ravel().tolist(), "error": fit.error.tolist(),
                "converged": fit.converged, "samples": fit.samples}

    # -- helpers -------------------------------------------------------------------------------------
    def _input_map(self, values: Sequence[float], what: str) -> dict[str, float]:
        if len(values) != len(self._inputs):
            raise _Refused("bad_size", f"{what} holds {len(values)} values; {self.name} has "
                                       f"{len(self._inputs)} inputs ({', '.join(self._inputs)})")
        if not _finite(values):
            raise _Refused("non_finite", f"{what} holds a non-finite value: {list(values)}")
        return dict(zip(self._inputs, (float(v) for v in values)))

    def _derivatives(self) -> list[list[float]]:
        assert self._sub is not None
        got = self._sub.derivatives()
        rows = []
        for name, q in zip(self._outputs, self._orders):
            given = _lookup(got, name, "derivatives()")
            if isinstance(given, str | bytes) or not isinstance(given, Iterable):
                raise _Refused("bad_values", f"derivatives() returned {_shown(given)} for output {name!r}; it must "
                                             f"give a list of {q} numbers, y..y^({q - 1}) (contract rule 4)")
            vals = [_number(v, "derivatives()", name, k) for k, v in enumerate(given)]
            if len(vals) != q:
                raise _Refused("bad_values", f"derivatives() gave {len(vals)} values for output {name!r} "
                                             f"of relative order {q}; it must give y..y^({q - 1})")
            rows.append(vals)
        return rows

    def _evaluate(self, sub: Subsystem, points: list[dict[str, float]], jacobian: bool
                  ) -> tuple[list[list[float]], list[list[list[float]]]]:
        top = []
        for u in points:
            got = sub.top(u)
            top.append([_number(_lookup(got, name, "top()"), "top()", name) for name in self._outputs])
        jac: list[list[list[float]]] = []
        if jacobian and self.has_jacobian:
            for u in points:
                got_j = sub.top_jacobian(u)
                # an input missing from an output's row means the derivative is zero
                jac.append([[_number(_lookup(got_j, o, "top_jacobian()").get(i, 0.0), "top_jacobian()", o, i)
                             for i in self._inputs] for o in self._outputs])
        return top, jac


def _read_checkpoint(path: Path) -> Checkpoint:
    """A checkpoint file (a :class:`Checkpoint` message; one written by an earlier version, a plain map, too)."""
    data = path.read_bytes()
    try:
        saved = decode(data)
    except ProtocolError:
        old = msgpack.unpackb(data, raw=False)  # before checkpoints were messages: the same fields in a map
        return Checkpoint(run_id=old["run"], state=old["state"], data=old["data"], reply=old.get("reply"),
                          attempt=old.get("attempt", 0))
    if not isinstance(saved, Checkpoint):
        raise _Refused("no_checkpoint", f"{path} holds a {saved.kind!r} message, not a checkpoint")
    return saved


def _number(value: Any, method: str, output: str, index: int | str | None = None) -> float:
    """A value the supplier's ``method`` returned for ``output`` (its ``index``-th derivative, or its derivative
    by input ``index``), as a float: an int, a float or a numpy number; a string, a boolean or anything else
    is refused naming the method and the output (contract rule 7), never converted."""
    if type(value) is float:  # the common case, first
        return value
    if (isinstance(value, numbers.Real) and not isinstance(value, bool)) or (
            isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"):
        return float(value)
    at = "" if index is None else f" at index {index}" if isinstance(index, int) else f", by input {index!r}"
    raise _Refused("bad_values", f"{method} returned {_shown(value)} for output {output!r}{at}; the values must be "
                                 "numbers (int or float), not strings or booleans (contract rule 7)")


def _shown(value: Any) -> str:
    """A value as a refusal shows it: its repr (shortened) and its type."""
    text = repr(value)
    return f"{text if len(text) <= 40 else text[:37] + '...'} (a {type(value).__name__})"


def _lookup(values: Mapping[str, Any], key: str, where: str) -> Any:
    try:
        return values[key]
    except (KeyError, TypeError):
        raise _Refused("bad_values", f"{where} returned no value for {key!r}") from None


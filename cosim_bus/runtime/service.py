"""A subsystem service: request bytes in, reply bytes out, around one supplier class (no I/O here).

The same object answers the in-memory transport and the Zenoh queryables, so what is tested in memory
is what runs on the bus. It never raises: every failure becomes an :class:`ErrorReply` and the service
keeps serving.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import msgpack

import numpy as np

from .. import PROTOCOL_VERSION, __version__
from ..errors import ProtocolError
from ..numerics.chebyshev import fit_adaptive
from ..protocol import (
    Capabilities,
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
    WindowFit,
    WindowSpec,
    decode,
    encode,
)
from ..subsystem import Description, Subsystem
from .loader import bind_parameters

__all__ = ["SubsystemService"]

log = logging.getLogger(__name__)


class _Refused(Exception):
    def __init__(self, code: str, message: str) -> None:
        self.code = code
        super().__init__(message)


def _finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)


class SubsystemService:
    """Serves one subsystem under the name ``name``.

    Parameters
    ----------
    factory
        The supplier's :class:`Subsystem` subclass; it is instantiated with the run's parameters on every
        describe request.
    name
        The subsystem's name in the system (``--name``).
    """

    def __init__(self, factory: type[Subsystem], name: str, state_dir: Path | None = None) -> None:
        self.factory = factory
        self.name = name
        # checkpoints after every step, on this machine only, when the class can save and restore its state
        self.state_dir = state_dir if state_dir is not None and factory.offers_checkpoints() else None
        if self.state_dir is not None:
            self.state_dir.mkdir(parents=True, exist_ok=True)
        self._sub: Subsystem | None = None
        self._run_id = ""
        self._inputs: list[str] = []
        self._outputs: list[str] = []
        self._orders: list[int] = []
        self._state = 0
        self._last_step: tuple[str, int, bytes] | None = None  # (run, step, encoded reply)
        self.served = 0

    # -- entry point ---------------------------------------------------------------------------------
    def handle(self, payload: bytes, expect: str | None = None) -> bytes:
        """Answer one request. ``expect`` is the message kind the key it arrived on serves, if any."""
        self.served += 1
        run_id, step = "", None
        try:
            msg = decode(payload)
            run_id = getattr(msg, "run_id", "")
            step = getattr(msg, "step", getattr(msg, "state", None))
            if expect is not None and msg.kind != expect:
                raise _Refused("wrong_kind", f"this key serves {expect!r} requests, got {msg.kind!r}")
            if msg.protocol != PROTOCOL_VERSION:
                raise _Refused(
                    "protocol",
                    f"protocol version {msg.protocol} is not supported; this service speaks "
                    f"{PROTOCOL_VERSION} (cosim-bus {__version__}): upgrade the older side",
                )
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
            return self._error(run_id, step, exc.code, str(exc))
        except Exception as exc:  # the supplier's code failed: report it, keep serving
            log.exception("subsystem %s failed", self.name)
            return self._error(run_id, step, "subsystem_exception",
                               f"{self.factory.__name__} raised {type(exc).__name__}: {exc}")

    def _error(self, run_id: str, step: int | None, code: str, message: str) -> bytes:
        return encode(ErrorReply(run_id=run_id, subsystem=self.name, step=step, code=code, message=message))

    # -- describe ------------------------------------------------------------------------------------
    def _describe(self, req: DescribeRequest) -> bytes:
        if req.subsystem != self.name:
            raise _Refused("wrong_subsystem", f"this service is {self.name!r}, not {req.subsystem!r}")
        problems = bind_parameters(self.factory, req.parameters)
        if problems:
            raise _Refused("bad_parameters", "; ".join(problems))
        try:
            sub = self.factory(**req.parameters)
        except (TypeError, ValueError) as exc:
            raise _Refused("bad_parameters", f"{self.factory.__name__}: {exc}") from exc
        desc = sub.describe()
        if not isinstance(desc, Description):
            raise _Refused("bad_description", f"{self.factory.__name__}.describe() must return a Description")
        self._sub, self._run_id, self._state, self._last_step = sub, req.run_id, 0, None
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
                                      checkpoints=self.state_dir is not None),
            initial=self._derivatives(),
            software=f"cosim-bus {__version__}; {self.factory.__module__}.{self.factory.__qualname__}",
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
        if self._last_step is not None and self._last_step[:2] == (req.run_id, req.step):
            return self._last_step[2]  # a retried request: answer from cache, never step twice
        if req.step != self._state:
            raise _Refused("out_of_order", f"expected step {self._state}, got step {req.step}")
        if not _finite([req.t, req.dt]):
            raise _Refused("non_finite", f"t = {req.t!r} and dt = {req.dt!r} must both be finite")
        u = self._input_map(req.inputs, "inputs")
        points = [self._input_map(p, f"points[{i}]") for i, p in enumerate(req.points)]
        if req.window is not None:
            self._check_window(req.window)
        sub.step(float(req.t), float(req.dt), u)
        self._state += 1
        # The state has moved on: whatever happens now is the answer to this step, also for a retry.
        try:
            top, jac = self._evaluate(sub, points, req.jacobian)
            window = self._fit_window(sub, req.window) if req.window is not None else None
            reply = encode(StepReply(run_id=req.run_id, subsystem=self.name, step=req.step,
                                     derivatives=self._derivatives(), top=top, jacobian=jac, window=window))
        except _Refused as exc:
            reply = self._error(req.run_id, req.step, exc.code, str(exc))
        except Exception as exc:
            log.exception("subsystem %s failed after step %d", self.name, req.step)
            reply = self._error(req.run_id, req.step, "subsystem_exception",
                                f"{self.factory.__name__} raised {type(exc).__name__}: {exc}")
        self._last_step = (req.run_id, req.step, reply)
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
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(msgpack.packb({"run": self._run_id, "state": self._state, "data": sub.save_state(),
                                       "reply": reply}, use_bin_type=True))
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
        saved = msgpack.unpackb(path.read_bytes(), raw=False)
        sub.restore_state(saved["data"])
        self._state = req.state
        self._last_step = (req.run_id, req.state - 1, saved["reply"]) if saved.get("reply") else None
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
        top, jac = self._evaluate(sub, points, req.jacobian)
        window = self._fit_window(sub, req.window) if req.window is not None else None
        return encode(TopReply(run_id=req.run_id, subsystem=self.name, state=self._state, top=top,
                               jacobian=jac, window=window))

    # -- window form of the z-query -----------------------------------------------------------------
    def _check_window(self, spec: WindowSpec) -> None:
        n = len(self._inputs)
        if len(spec.center) != n or any(len(a) != n for a in spec.axes):
            raise _Refused("bad_size", f"the window's center and axes must hold {n} values each")
        if not (_finite(spec.center) and all(_finite(a) for a in spec.axes)):
            raise _Refused("non_finite", "the window holds a non-finite value")

    def _fit_window(self, sub: Subsystem, spec: WindowSpec) -> WindowFit:
        center = np.asarray(spec.center, dtype=float)
        axes = np.asarray(spec.axes, dtype=float)
        names = self._inputs

        def f(theta: np.ndarray) -> np.ndarray:
            rows = center + theta @ axes
            return np.array([[float(_lookup(got, o, "top()")) for o in self._outputs]
                             for got in (sub.top(dict(zip(names, r.tolist()))) for r in rows)])

        fit = fit_adaptive(f, axes.shape[0], len(self._outputs), spec.tol, spec.max_samples)
        return WindowFit(degree=fit.degree, coefficients=fit.coeffs.ravel().tolist(),
                         error=fit.error.tolist(), converged=fit.converged, samples=fit.samples)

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
            vals = [float(v) for v in _lookup(got, name, "derivatives()")]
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
            top.append([float(_lookup(got, name, "top()")) for name in self._outputs])
        jac: list[list[list[float]]] = []
        if jacobian and self.factory.offers_jacobian():
            for u in points:
                got_j = sub.top_jacobian(u)
                # an input missing from an output's row means the derivative is zero
                jac.append([[float(_lookup(got_j, o, "top_jacobian()").get(i, 0.0)) for i in self._inputs]
                            for o in self._outputs])
        return top, jac


def _lookup(values: Mapping[str, Any], key: str, where: str) -> Any:
    try:
        return values[key]
    except (KeyError, TypeError):
        raise _Refused("bad_values", f"{where} returned no value for {key!r}") from None


# Used by the transports' type hints: a handler answers payload bytes with reply bytes.
Handler = Callable[[bytes], bytes]

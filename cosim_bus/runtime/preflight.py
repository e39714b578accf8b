"""What is checked through the live subsystems before step 0, without stepping them.

:func:`initial_jacobian` evaluates s and ds/dz at the initial point (one round of z-queries at state 0);
:func:`check_initial_jacobian` refuses a system whose ds/dz is singular there, naming the junctions and
ports involved; :func:`describe_system` is what ``cosim describe`` prints.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, CosimError, SingularJacobianError
from ..numerics import fd_steps, newton_direction
from ..protocol import TopReply, TopRequest, decode, encode
from .coordinator import Coordinator
from .junctions import describe, expand_junctions, singular_culprits
from .zquery import absorb, stencil

__all__ = ["initial_jacobian", "check_initial_jacobian", "describe_system"]

FloatArray = NDArray[np.float64]


def initial_jacobian(co: Coordinator) -> tuple[FloatArray, FloatArray] | None:
    """s and J = ds/dz at (x_0, z_0), by one round of z-queries at state 0 (no subsystem is stepped).

    Returns None when a subsystem refuses the query (the run reports that itself).
    """
    plan = co.plan if co.plan is not None else co.handshake()
    z = plan.z0
    h = fd_steps(z, co.config.coordinator.fd_step)
    d = np.concatenate([np.asarray(co.descriptions[sp.name].initial[j], dtype=float)
                        for sp in plan.subsystems for j in range(len(sp.outputs))] or [np.zeros(0)])
    off = np.concatenate([[0], np.cumsum(plan.orders)])[:-1].astype(np.intp)
    y = np.where(plan.orders == 0, 0.0, d[np.where(plan.orders == 0, 0, off)]) if d.size else \
        np.zeros(len(plan.outputs))
    requests = {sp.name: encode(TopRequest(run_id=co.run_id, state=0, jacobian=sp.analytic,
                                           points=stencil(sp, sp.offset + sp.Gz @ z + sp.Gy @ y, h, True)))
                for sp in plan.subsystems if sp.queried}
    if not requests:
        return None
    raw = co.exchange.raw("top", requests)
    T = np.zeros(len(plan.outputs))
    dTdz = np.zeros((len(plan.outputs), len(z)))
    for sp in plan.subsystems:
        if sp.name not in requests:
            continue
        try:
            rep = decode(raw[sp.name])
            if not isinstance(rep, TopReply):
                return None
            absorb(sp, rep.top, rep.jacobian, True, h, T, dTdz, 0)
        except CosimError:  # unreadable, refused or malformed: the run reports it itself
            return None
    return plan.maps.s(d, T, z), plan.maps.jacobian(dTdz)


def check_initial_jacobian(co: Coordinator) -> FloatArray | None:
    """Refuse to start when ds/dz is singular at the initial point; return J otherwise.

    Raises
    ------
    ConfigError
        Naming the boundary variables and constraints involved, with the junction and port each comes
        from and the causality or derivative that would make the junction solvable. Nothing was stepped.
    """
    got = initial_jacobian(co)
    if got is None:
        return None
    s, J = got
    try:
        newton_direction(J, s)
        return J
    except SingularJacobianError as exc:
        problem = str(exc)
    assert co.plan is not None
    expansion = expand_junctions(co.config, co.descriptions)
    raise ConfigError([f"ds/dz at the initial point (z0 = {co.plan.z0.tolist()}): {problem}; no z can "
                       "satisfy the constraints there, nothing was stepped",
                       *singular_culprits(J, co.plan, expansion)])


def describe_system(co: Coordinator) -> tuple[dict[str, Any], ConfigError | None]:
    """Handshake (if not done), compile, and evaluate ds/dz at the initial point; nothing is stepped.

    Returns the summary of :func:`describe` with ``initial_jacobian`` added, and the error a singular
    ds/dz would raise before step 0 (None if it is regular).
    """
    plan = co.plan if co.plan is not None else co.handshake()
    info = describe(co.config, co.descriptions, plan)
    problem: ConfigError | None = None
    got = initial_jacobian(co)
    if got is None:
        info["initial_jacobian"] = None
    else:
        J = got[1]
        cond = float(np.linalg.cond(J))
        info["initial_jacobian"] = {"shape": list(J.shape), "condition": cond if np.isfinite(cond) else None,
                                    "matrix": J.tolist()}
        try:
            check_initial_jacobian(co)
        except ConfigError as exc:
            problem = exc
    return info, problem



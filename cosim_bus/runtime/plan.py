"""Compile a system file and the subsystems' descriptions into matrices the coordinator loop uses.

Global orders: subsystems as in the file; outputs subsystem by subsystem, in each subsystem's declared
order; boundary variables and constraints as in the file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import Settings
from ..errors import ConfigError
from ..numerics import ConstraintMaps, build_constraint_maps, dae_index
from ..protocol import DescribeReply
from .junctions import Expansion, expand_junctions

__all__ = ["SubsystemPlan", "Plan", "compile_plan"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SubsystemPlan:
    """How one subsystem is wired: u = offset + Gz z + Gy y (y: all outputs' current values)."""

    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    orders: tuple[int, ...]
    out_slice: slice  # its outputs in the global output vector
    d_slice: slice  # its derivatives in the global derivative vector
    offset: FloatArray  # (n_in,)
    Gz: FloatArray  # (n_in, p)
    Gy: FloatArray  # (n_in, m)
    analytic: bool  # the coordinator uses its top_jacobian
    queried: bool  # its top values enter s or g, or it has outputs of order 0
    fd_columns: tuple[int, ...]  # boundary variables that reach it (finite-difference columns)


@dataclass(frozen=True)
class Plan:
    """Everything the coordinator loop needs, as arrays."""

    subsystems: tuple[SubsystemPlan, ...]
    boundary: tuple[str, ...]
    constraints: tuple[str, ...]
    outputs: tuple[str, ...]  # "A.y"
    orders: NDArray[np.intp]  # (m,)
    maps: ConstraintMaps
    z0: FloatArray
    expansion: Expansion  # the system with its junctions written out, and what each compiled into
    consistent: NDArray[np.bool_]  # (p,) the boundary variables whose z0 the coordinator solves for

    @property
    def index(self) -> NDArray[np.intp]:
        return self.maps.index

    def columns(self) -> list[str]:
        """The header of results.csv."""
        return (["t"] + [f"z.{b}" for b in self.boundary] + [f"s.{c}" for c in self.constraints]
                + [f"g.{c}" for c in self.constraints] + list(self.outputs) + ["remnant"])


def compile_plan(config: Settings, descriptions: Mapping[str, DescribeReply]) -> Plan:
    """Check the file against what the subsystems say they are, and build the :class:`Plan`.

    Raises
    ------
    ConfigError
        Listing every unknown port, unconnected input, and constraint the subsystems cannot serve.
    """
    # [[junction]] tables become boundary variables, constraints and input links (hand-written ones first)
    expansion = expand_junctions(config, descriptions)
    config = expansion.config
    problems: list[str] = []
    bnames = [b.name for b in config.boundaries]
    bidx = {b: i for i, b in enumerate(bnames)}
    p = len(bnames)

    # global output order
    outputs: list[str] = []
    orders: list[int] = []
    oidx: dict[str, int] = {}
    for s in config.subsystems:
        for o in descriptions[s.name].outputs:
            oidx[f"{s.name}.{o.name}"] = len(outputs)
            outputs.append(f"{s.name}.{o.name}")
            orders.append(o.order)
    m = len(outputs)

    def output_index(ref: str, where: str) -> int | None:
        if ref in oidx:
            return oidx[ref]
        sub = ref.partition(".")[0]
        have = ", ".join(o.name for o in descriptions[sub].outputs) if sub in descriptions else ""
        problems.append(f"{where}: subsystem {sub} has no output {ref.partition('.')[2]!r} (outputs: {have})")
        return None

    # inputs
    wiring = []
    d_start = o_start = 0
    for s in config.subsystems:
        desc = descriptions[s.name]
        ins = [i.name for i in desc.inputs]
        links = s.inputs
        offset, Gz, Gy = np.zeros(len(ins)), np.zeros((len(ins), p)), np.zeros((len(ins), m))
        for port in links:
            if port not in ins:
                problems.append(f"subsystem.{s.name}.inputs.{port}: {s.name} has no input {port!r} "
                                f"(inputs: {', '.join(ins) or 'none'})")
        described = {o.name: o.order for o in desc.outputs}
        for out, expected in s.orders.items():
            if out not in described:
                problems.append(f"subsystem.{s.name}.orders.{out}: {s.name} has no output {out!r} "
                                f"(outputs: {', '.join(described) or 'none'})")
            elif described[out] != expected:
                problems.append(f"subsystem.{s.name}.orders.{out}: the system file expects relative order {expected}, "
                                f"but {s.name} describes {described[out]} (a changed model?); update the file "
                                "or ask its supplier")
        for a, port in enumerate(ins):
            link = links.get(port)
            if link is None:
                problems.append(f"subsystem.{s.name}.inputs.{port}: input {port!r} is not connected; "
                                f"feed it from a boundary variable or an output, e.g. {port} = \"{bnames[0]}\""
                                if bnames else f"subsystem.{s.name}.inputs.{port}: input is not connected")
                continue
            offset[a] = link.offset
            for src, gain in link.terms:
                if "." in src:
                    j = output_index(src, f"subsystem.{s.name}.inputs.{port}")
                    if j is not None:
                        Gy[a, j] += gain
                elif src in bidx:
                    Gz[a, bidx[src]] += gain
        n_out = len(desc.outputs)
        q = [o.order for o in desc.outputs]
        wiring.append((s.name, desc, ins, q, slice(o_start, o_start + n_out),
                       slice(d_start, d_start + sum(q)), offset, Gz, Gy))
        o_start += n_out
        d_start += sum(q)

    # constraints
    b0 = np.array([c.b0 for c in config.constraints], dtype=float)
    B, C = np.zeros((p, m)), np.zeros((p, p))
    for i, c in enumerate(config.constraints):
        for ref, coef in c.outputs.items():
            j = output_index(ref, f"constraint.{c.name}.outputs")
            if j is not None:
                B[i, j] += coef
        for bname, coef in c.boundary.items():
            C[i, bidx[bname]] += coef
    driven_sub = {w[0]: bool(np.any(w[7] != 0)) for w in wiring}
    driven = [driven_sub[ref.partition(".")[0]] for ref in outputs]
    if problems:
        raise ConfigError(problems)

    for i, c in enumerate(config.constraints):
        used = np.flatnonzero(B[i])
        try:
            r = dae_index(bool(np.any(C[i] != 0)), [orders[j] for j in used if driven[j]])
        except ValueError:
            problems.append(
                f"constraint.{c.name}: depends on no boundary variable; add a 'boundary' term or an output of "
                "a subsystem whose inputs are fed by a boundary variable")
            continue
        for j_out in used:
            if orders[j_out] < r - 1:
                problems.append(
                    f"constraint.{c.name}: has index {r} and needs {outputs[j_out]} up to derivative {r - 1}, but "
                    f"that output's relative order is {orders[j_out]} (it exposes y..y^({orders[j_out]})); give it a "
                    "subsystem that exposes more derivatives, or add an explicit boundary term (index 1)")
    if problems:
        raise ConfigError(problems)
    maps = build_constraint_maps(b0, B, C, orders, driven, config.coordinator.lam)

    subs = []
    use_analytic = config.coordinator.jacobian == "auto"
    for name, desc, ins, q, osl, dsl, offset, Gz, Gy in wiring:
        needed = bool(np.any(maps.St[:, osl] != 0) or np.any(maps.Gt[:, osl] != 0) or 0 in q)
        subs.append(SubsystemPlan(
            name=name, inputs=tuple(ins), outputs=tuple(o.name for o in desc.outputs), orders=tuple(q),
            out_slice=osl, d_slice=dsl, offset=offset, Gz=Gz, Gy=Gy,
            analytic=use_analytic and desc.capabilities.jacobian, queried=needed,
            fd_columns=tuple(int(c) for c in np.flatnonzero(np.any(Gz != 0, axis=0))),
        ))
    return Plan(subsystems=tuple(subs), boundary=tuple(bnames),
                constraints=tuple(c.name for c in config.constraints), outputs=tuple(outputs),
                orders=np.asarray(orders, dtype=np.intp), maps=maps,
                z0=np.array([b.initial for b in config.boundaries], dtype=float), expansion=expansion,
                consistent=np.array([b.consistent for b in config.boundaries], dtype=bool))

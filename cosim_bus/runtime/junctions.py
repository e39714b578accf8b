"""The system file's ``[[junction]]`` tables against the subsystems' descriptions.

:func:`expand_junctions` reads each bond's causality from the descriptions (a port that is an output is
decided by its subsystem, an input is received), compiles the junctions with the pure kernel
:mod:`cosim_bus.numerics.junctions`, and returns the system with the generated boundary variables,
constraints and input links written out as if by hand (``runtime.preflight`` says what a compilation
produced, and names the junctions and ports behind a singular ds/dz at the initial point).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import cast

import numpy as np
from numpy.typing import NDArray

from ..config import resolved
from ..config.resolved import Boundary, Constraint, Link, Settings
from ..errors import ConfigError
from ..numerics.junctions import Bond, Compiled, Junction, Port, compile_junctions
from ..protocol import DescribeReply

__all__ = ["Expansion", "expand_junctions", "column_units"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Expansion:
    """The system with its junctions written out, and what each junction compiled into."""

    config: Settings
    compiled: tuple[Compiled, ...]

    def origin(self) -> dict[str, tuple[Compiled, str]]:
        """``{boundary or constraint name: (its junction, "boundary" | "constraint")}``."""
        out: dict[str, tuple[Compiled, str]] = {}
        for c in self.compiled:
            out.update({v.name: (c, "boundary") for v in c.boundary})
            out.update({r.name: (c, "constraint") for r in c.rows})
        return out


def _port(spec: resolved.Junction, sub: str, desc: DescribeReply, key: str, name: str | None,
          problems: list[str]) -> Port | None:
    """A bond's port with its causality from the description: an output is decided by the subsystem."""
    if name is None:
        return None
    outs = {o.name: o.order for o in desc.outputs}
    ins = {p.name for p in desc.inputs}
    if name in outs:
        return Port(name, True, outs[name])
    if name in ins:
        return Port(name, False)
    problems.append(f"junction.{spec.name}.bond.{sub}.{key}: {sub} has no port {name!r} "
                    f"(inputs: {', '.join(sorted(ins)) or 'none'}; outputs: {', '.join(sorted(outs)) or 'none'})")
    return None


def _declared(spec: resolved.Junction, descriptions: Mapping[str, DescribeReply], problems: list[str]) -> Junction:
    effort = spec.kind == "common-effort"
    bonds = []
    for b in spec.bonds:
        desc = descriptions[b.subsystem]
        e = _port(spec, b.subsystem, desc, "effort", b.effort, problems)
        f = _port(spec, b.subsystem, desc, "flow", b.flow, problems)
        integral = _port(spec, b.subsystem, desc, "momentum", b.momentum, problems) if effort else \
            _port(spec, b.subsystem, desc, "displacement", b.displacement, problems)
        bonds.append(Bond(b.subsystem, e if effort else f, f if effort else e, integral, b.sign, b.initial))
    return Junction(spec.name, effort, tuple(bonds), spec.initial, spec.eliminate)


def _declared_units(desc: DescribeReply) -> dict[str, str]:
    """The units a subsystem's description declares, by port (inputs and outputs)."""
    units = {p.name: p.unit for p in desc.inputs if p.unit}
    units.update({o.name: o.unit for o in desc.outputs if o.unit})
    return units


def _variable_unit(spec: resolved.Junction, feeds: tuple[str, ...], descriptions: Mapping[str, DescribeReply]) -> str:
    """The unit of a boundary variable a junction introduces: the one the junction's ports of its kind (the
    efforts or the flows of the inputs it feeds) declare, inputs or outputs, when they agree; "" otherwise."""
    roles = {role for ref in feeds for b in spec.bonds for role in ("effort", "flow")
             if f"{b.subsystem}.{getattr(b, role)}" == ref}
    if len(roles) != 1:
        return ""
    role = roles.pop()
    units = {u for b in spec.bonds if (u := _declared_units(descriptions[b.subsystem]).get(getattr(b, role) or ""))}
    return units.pop() if len(units) == 1 else ""


def column_units(expansion: Expansion, descriptions: Mapping[str, DescribeReply]) -> dict[str, str]:
    """The unit of each results.csv column that has one (the ``units`` of summary.json).

    ``z.NAME``: the boundary variable's ``unit`` in the system file; a boundary variable a junction
    introduces has the unit of the junction's ports of its kind (efforts or flows); one without either has the
    unit that the inputs it feeds declare, when they agree. ``SUBSYSTEM.PORT``: the unit the output declares.
    ``g.NAME`` and ``s.NAME``: the unit that all the outputs and boundary variables of the constraint share
    (s = sum_k C(r-1, k) lambda^k g^(k) has the unit of g).
    """
    expanded = expansion.config
    units = {f"z.{b.name}": b.unit for b in expanded.boundaries if b.unit}
    for name, desc in descriptions.items():
        units.update({f"{name}.{o.name}": o.unit for o in desc.outputs if o.unit})
    fed: dict[str, set[str]] = {}
    for s in expanded.subsystems:
        declared = _declared_units(descriptions[s.name]) if s.name in descriptions else {}
        for port, link in s.inputs.items():
            for src, _ in link.terms:
                fed.setdefault(src, set()).add(declared.get(port, ""))
    for b in expanded.boundaries:
        feeds = fed.get(b.name, set())
        if f"z.{b.name}" not in units and len(feeds) == 1 and "" not in feeds:
            units[f"z.{b.name}"] = next(iter(feeds))
    for c in expanded.constraints:
        found = {units.get(term) for term in (*c.outputs, *(f"z.{z}" for z in c.boundary))}
        if len(found) == 1 and None not in found:
            units[f"g.{c.name}"] = units[f"s.{c.name}"] = cast(str, found.pop())
    return units


def expand_junctions(config: Settings, descriptions: Mapping[str, DescribeReply]) -> Expansion:
    """Compile the junctions of ``config`` with the causality the descriptions give.

    The result's config has no junctions left: generated boundary variables and constraints follow the
    hand-written ones (junctions in file order), generated links are added to the subsystems' inputs.

    Raises
    ------
    ConfigError
        Naming ``junction.<name>.bond.<subsystem>`` for an unknown port, an undetermined or
        over-determined junction, or an index its outputs cannot serve.
    """
    if not config.junctions:
        return Expansion(config, ())
    problems: list[str] = []
    junctions = [_declared(spec, descriptions, problems) for spec in config.junctions]
    if problems:
        raise ConfigError(problems)
    orders = {f"{s.name}.{o.name}": o.order for s in config.subsystems for o in descriptions[s.name].outputs}
    hand = {b.name for b in config.boundaries}
    driven = {s.name for s in config.subsystems
              if any(src in hand for link in s.inputs.values() for src, _ in link.terms)}
    compiled = compile_junctions(junctions, orders, driven, hand, {c.name for c in config.constraints})

    links: dict[str, dict[str, Link]] = {}
    for c in compiled:
        for link in c.links:
            links.setdefault(link.subsystem, {})[link.port] = Link(tuple((src, float(g)) for src, g in link.terms))
    subsystems = tuple(s if s.name not in links else
                       dataclasses.replace(s, inputs=MappingProxyType({**s.inputs, **links[s.name]}))
                       for s in config.subsystems)
    specs = {spec.name: spec for spec in config.junctions}
    boundaries = (*config.boundaries, *(Boundary(v.name, v.initial, _variable_unit(specs[c.junction], v.feeds,
                                                                                   descriptions))
                                        for c in compiled for v in c.boundary))
    constraints = (*config.constraints, *(Constraint(r.name, 0.0, MappingProxyType(dict(r.outputs)),
                                                     MappingProxyType(dict(r.boundary)))
                                          for c in compiled for r in c.rows))
    if not boundaries:
        quiet = ", ".join(c.junction for c in compiled)
        raise ConfigError(f"no causal conflict anywhere: every junction ({quiet}) has exactly one element that "
                          "decides its common variable and there is no [[boundary]], so the coordinator has "
                          "nothing to solve; couple these subsystems with ordinary inputs instead")
    expanded = config.replace(subsystems=subsystems, boundaries=boundaries, constraints=constraints, junctions=())
    return Expansion(expanded, tuple(compiled))

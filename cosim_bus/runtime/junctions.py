"""The system file's ``[[junction]]`` tables against the subsystems' descriptions.

:func:`expand_junctions` reads each bond's causality from the descriptions (a port that is an output is
decided by its subsystem, an input is received), compiles the junctions with the pure kernel
:mod:`cosim_bus.numerics.junctions`, and returns the system with the generated boundary variables,
constraints and input links written out as if by hand. :func:`singular_culprits` names the junctions and
ports behind a singular ds/dz (``runtime.preflight`` evaluates it at the initial point). :func:`describe`
says what the compilation produced.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..config import BoundarySpec, ConstraintSpec, InputLink, JunctionSpec, SystemConfig
from ..errors import ConfigError
from ..numerics.junctions import Bond, Compiled, Junction, Port, compile_junctions, format_terms
from ..protocol import DescribeReply

if TYPE_CHECKING:
    from .plan import Plan

__all__ = ["Expansion", "expand_junctions", "singular_culprits", "describe", "render"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Expansion:
    """The system with its junctions written out, and what each junction compiled into."""

    config: SystemConfig
    compiled: tuple[Compiled, ...]

    def origin(self) -> dict[str, tuple[Compiled, str]]:
        """``{boundary or constraint name: (its junction, "boundary" | "constraint")}``."""
        out: dict[str, tuple[Compiled, str]] = {}
        for c in self.compiled:
            out.update({v.name: (c, "boundary") for v in c.boundary})
            out.update({r.name: (c, "constraint") for r in c.rows})
        return out


def _port(spec: JunctionSpec, sub: str, desc: DescribeReply, key: str, name: str | None,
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


def _declared(spec: JunctionSpec, descriptions: Mapping[str, DescribeReply], problems: list[str]) -> Junction:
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


def expand_junctions(config: SystemConfig, descriptions: Mapping[str, DescribeReply]) -> Expansion:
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
              if any(src in hand for link in s.links().values() for src, _ in link.terms())}
    compiled = compile_junctions(junctions, orders, driven, hand, {c.name for c in config.constraints})

    links: dict[str, dict[str, InputLink]] = {}
    for c in compiled:
        for link in c.links:
            links.setdefault(link.subsystem, {})[link.port] = InputLink.model_construct(
                from_=[src for src, _ in link.terms], gain=[g for _, g in link.terms], offset=0.0)
    subsystems = [s if s.name not in links else s.model_copy(update={"inputs": {**s.inputs, **links[s.name]}})
                  for s in config.subsystems]
    boundaries = [*config.boundaries, *(BoundarySpec.model_construct(name=v.name, initial=v.initial, unit="")
                                        for c in compiled for v in c.boundary)]
    constraints = [*config.constraints, *(ConstraintSpec.model_construct(
        name=r.name, b0=0.0, outputs=dict(r.outputs), boundary=dict(r.boundary)) for c in compiled for r in c.rows)]
    if not boundaries:
        quiet = ", ".join(c.junction for c in compiled)
        raise ConfigError(f"no causal conflict anywhere: every junction ({quiet}) has exactly one element that "
                          "decides its common variable and there is no [[boundary]], so the coordinator has "
                          "nothing to solve; couple these subsystems with ordinary inputs instead")
    expanded = config.model_copy(update={"subsystems": subsystems, "boundaries": boundaries,
                                         "constraints": constraints, "junctions": []})
    return Expansion(expanded, tuple(compiled))


def singular_culprits(J: FloatArray, plan: Plan, expansion: Expansion) -> list[str]:
    origin = expansion.origin()
    scale = max(float(np.abs(J).max()), 1e-300)
    tiny = 1e-12 * scale
    lines = []

    def label_boundary(name: str) -> str:
        if name in origin:
            c = origin[name][0]
            v = next(v for v in c.boundary if v.name == name)
            return f"junction.{c.junction}: boundary variable {name} ({v.meaning}, fed to {', '.join(v.feeds)})"
        return f"boundary.{name}"

    def label_row(name: str) -> str:
        if name in origin:
            c = origin[name][0]
            r = next(r for r in c.rows if r.name == name)
            return f"junction.{c.junction}: constraint {name} ({r.meaning}, index {r.index})"
        return f"constraint.{name}"

    cols = [c for c in range(J.shape[1]) if float(np.abs(J[:, c]).max()) <= tiny]
    rows = [i for i in range(J.shape[0]) if float(np.abs(J[i]).max()) <= tiny]
    for col in cols:
        name = plan.boundary[col]
        if name not in origin:
            lines.append(f"boundary.{name} moves no sliding variable at the initial point: the top derivatives "
                         "of the outputs it reaches do not depend on it there")
            continue
        c = origin[name][0]
        v = next(v for v in c.boundary if v.name == name)
        common, summed = _words(origin, name)
        if c.case == "scalar conflict":
            fed = {f.partition(".")[0] for f in v.feeds}
            flows = ", ".join(ref for r in c.rows for ref, _ in r.outputs if ref.partition(".")[0] in fed)
            lines.append(f"{label_boundary(name)} moves no sliding variable at the initial point: no element's "
                         f"{summed} ({flows}) responds to the {common} within its declared relative order there. "
                         f"One of them must (declare the relative order at which its {summed} does respond), "
                         f"or one element must decide the {common} (output it)")
        else:
            sub = v.feeds[0].partition(".")[0]
            lines.append(f"{label_boundary(name)} moves no sliding variable at the initial point: the {common} "
                         f"of {sub} does not respond to the {summed} it is fed ({v.feeds[0]}) within its declared "
                         f"relative order there. {sub} must (declare the relative order at which it does), or "
                         f"take the {common} as input so that the junction feeds it")
    for i in rows:
        name = plan.constraints[i]
        words = _words(origin, name)
        lines.append(f"{label_row(name)} responds to no boundary variable at the initial point: none of its "
                     f"outputs' top derivatives depends on the {words[1]} or {words[0]} it is fed there; an "
                     f"element in it must respond within its declared relative order")
    if not cols and not rows:
        _, _, vt = np.linalg.svd(J)
        null = vt[-1]
        involved = [plan.boundary[c] for c in np.flatnonzero(np.abs(null) > 0.1 * np.abs(null).max())]
        lines.append("the columns of " + ", ".join(label_boundary(n) for n in involved) + " are linearly "
                     "dependent: these boundary variables act on the constraints in the same proportion, so "
                     "no combination of them can move every constraint. A bond whose 'sign' does not match "
                     "the direction in which its subsystem counts the flow gives exactly this: check the "
                     "signs of these bonds")
    return lines


def _words(origin: Mapping[str, tuple[Compiled, str]], name: str) -> tuple[str, str]:
    if name in origin and origin[name][0].kind == "common-flow":
        return "flow", "effort"
    return "effort", "flow"


# -- what the compilation produced ------------------------------------------------------------------
def describe(config: SystemConfig, descriptions: Mapping[str, DescribeReply], plan: Plan) -> dict[str, Any]:
    """A plain summary (JSON-ready) of subsystems, junctions, boundary variables, constraints and links."""
    expansion = expand_junctions(config, descriptions)
    origin = expansion.origin()
    index = dict(zip(plan.constraints, (int(r) for r in plan.index)))
    subsystems = [{"name": s.name, "source": s.source,
                   "inputs": [p.name for p in descriptions[s.name].inputs],
                   "outputs": {o.name: o.order for o in descriptions[s.name].outputs},
                   "jacobian": bool(descriptions[s.name].capabilities.jacobian)} for s in config.subsystems]
    junctions = [{"name": c.junction, "kind": c.kind, "case": c.case, "providers": list(c.providers),
                  "boundary": [v.name for v in c.boundary], "constraints": [r.name for r in c.rows],
                  "links": [ln.target for ln in c.links], "notes": list(c.notes)} for c in expansion.compiled]
    boundary = []
    for name, z0 in zip(plan.boundary, plan.z0.tolist()):
        if name in origin:
            v = next(v for v in origin[name][0].boundary if v.name == name)
            boundary.append({"name": name, "initial": z0, "junction": origin[name][0].junction,
                             "meaning": v.meaning, "feeds": list(v.feeds)})
        else:
            feeds = [f"{s.name}.{port}" for s in config.subsystems for port, link in s.links().items()
                     if any(src == name for src, _ in link.terms())]
            boundary.append({"name": name, "initial": z0, "junction": None, "meaning": "", "feeds": feeds})
    constraints = []
    ex = expansion.config
    for c in ex.constraints:
        text = format_terms([*c.outputs.items(), *c.boundary.items()])
        if c.b0:
            text = f"{c.b0:g} + {text}"
        meaning = ""
        if c.name in origin:
            meaning = next(r.meaning for r in origin[c.name][0].rows if r.name == c.name)
        constraints.append({"name": c.name, "index": index[c.name], "equation": f"{text} = 0",
                            "junction": origin[c.name][0].junction if c.name in origin else None,
                            "meaning": meaning})
    bnames = set(plan.boundary)
    ordinary = []
    junction_links = {ln.target: (c.junction, ln.meaning) for c in expansion.compiled for ln in c.links}
    for s in ex.subsystems:
        for port, link in s.links().items():
            terms = link.terms()
            if all(src in bnames for src, _ in terms):
                continue  # fed by boundary variables only: listed with them
            src = format_terms(terms)
            if link.offset:
                src = f"{link.offset:g} + {src}"
            where = junction_links.get(f"{s.name}.{port}")
            ordinary.append({"input": f"{s.name}.{port}", "from": src,
                             "junction": where[0] if where else None, "meaning": where[1] if where else ""})
    return {"subsystems": subsystems, "junctions": junctions, "boundary": boundary,
            "constraints": constraints, "links": ordinary}


def render(info: Mapping[str, Any]) -> list[str]:
    """The text ``cosim describe`` prints for a :func:`describe_system` summary."""
    lines = [f"subsystems ({len(info['subsystems'])})"]
    w = max(len(s["name"]) for s in info["subsystems"])
    for s in info["subsystems"]:
        outs = ", ".join(f"{o} (q={q})" for o, q in s["outputs"].items()) or "none"
        lines.append(f"  {s['name']:<{w}}  inputs: {', '.join(s['inputs']) or 'none'}; outputs: {outs}"
                     + ("; analytic d y^(q)/du" if s["jacobian"] else ""))
    for j in info["junctions"]:
        who = (f"; {', '.join(j['providers'])} decide{'s' if len(j['providers']) == 1 else ''} the "
               f"{'effort' if j['kind'] == 'common-effort' else 'flow'}") if j["providers"] else \
            f"; no bond decides the {'effort' if j['kind'] == 'common-effort' else 'flow'}"
        lines.append(f"junction {j['name']} ({j['kind']}): {j['case']}{who}")
        lines.append(f"  boundary variables: {', '.join(j['boundary']) or 'none'}; constraints: "
                     f"{', '.join(j['constraints']) or 'none'}; inputs fed: {', '.join(j['links']) or 'none'}")
        lines += [f"  {note}" for note in j["notes"]]
    lines.append(f"boundary variables ({len(info['boundary'])})")
    w = max((len(b["name"]) for b in info["boundary"]), default=0)
    for b in info["boundary"]:
        src = f"  [junction {b['junction']}: {b['meaning']}]" if b["junction"] else ""
        lines.append(f"  {b['name']:<{w}}  initial {b['initial']:.6g}; feeds {', '.join(b['feeds'])}{src}")
    lines.append(f"constraints ({len(info['constraints'])})")
    w = max((len(c["name"]) for c in info["constraints"]), default=0)
    for c in info["constraints"]:
        src = f"  [junction {c['junction']}]" if c["junction"] else ""
        lines.append(f"  {c['name']:<{w}}  index r = {c['index']}:  {c['equation']}{src}")
    lines.append(f"ordinary links ({len(info['links'])})")
    for ln in info["links"]:
        src = f"  [junction {ln['junction']}: {ln['meaning']}]" if ln["junction"] else ""
        lines.append(f"  {ln['input']} <- {ln['from']}{src}")
    J = info.get("initial_jacobian")
    if J is not None:
        cond = "inf" if J["condition"] is None else f"{J['condition']:.3g}"
        lines.append(f"ds/dz at the initial point: {J['shape'][0]} x {J['shape'][1]}, condition number {cond}")
    return lines

"""What is checked through the live subsystems before step 0, without stepping them.

:func:`initial_jacobian` evaluates s and ds/dz at the initial point (one round of z-queries at state 0);
:func:`check_initial_jacobian` refuses a system whose ds/dz is singular there, naming the junctions and
ports involved (:func:`singular_culprits`); :func:`describe_system` and :func:`render` are what
``cosim describe`` prints.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..config.resolved import Settings
from ..errors import ConfigError, CosimError, SingularJacobianError
from ..numerics import newton_direction
from ..numerics.junctions import Compiled, format_terms
from ..protocol import DescribeReply
from .coordinator import Coordinator
from .junctions import Expansion
from .plan import Plan
from .stepper import Stepper

__all__ = ["initial_jacobian", "check_initial_jacobian", "describe_system", "describe", "render", "singular_culprits"]

FloatArray = NDArray[np.float64]


def initial_jacobian(co: Coordinator) -> tuple[FloatArray, FloatArray] | None:
    """s and J = ds/dz at (x_0, z_0), by one round of z-queries at state 0 (no subsystem is stepped): the
    stepper's own query, before its first step.

    Returns None when no subsystem is queried, or one refuses the query (the run reports that itself).
    """
    plan = co.plan if co.plan is not None else co.handshake()
    if not any(sp.queried for sp in plan.subsystems):
        return None
    try:
        stepper = Stepper(co, plan)
        dTdz = stepper.query(plan.z0, True, stepper.outputs())
    except CosimError:  # unreadable, refused or malformed: the run reports it itself
        return None
    assert dTdz is not None
    return plan.maps.s(stepper.d, stepper.T, plan.z0), plan.maps.jacobian(dTdz)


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
    expansion = co.plan.expansion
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
def describe(config: Settings, descriptions: Mapping[str, DescribeReply], plan: Plan) -> dict[str, Any]:
    """A plain summary (JSON-ready) of subsystems, junctions, boundary variables, constraints and links."""
    expansion = plan.expansion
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
            feeds = [f"{s.name}.{port}" for s in config.subsystems for port, link in s.inputs.items()
                     if any(src == name for src, _ in link.terms)]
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
        for port, link in s.inputs.items():
            terms = list(link.terms)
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

"""Problems that involve more than one table: names, references, counts, the time grid, the junctions' bonds."""

from __future__ import annotations

import math

from .schema import SystemConfig

__all__ = ["cross_check", "MAX_STEPS"]

#: The most macro steps a run may have (t_end / dt; also output_interval / dt): 1e9.
MAX_STEPS = 1e9


def cross_check(config: SystemConfig) -> list[str]:
    """Problems that involve more than one table: names, references, counts, the time grid."""
    problems: list[str] = []
    subs = {s.name for s in config.subsystems}
    bounds = {b.name for b in config.boundaries}
    for table, names in (("subsystem", [s.name for s in config.subsystems]),
                         ("boundary", [b.name for b in config.boundaries]),
                         ("constraint", [c.name for c in config.constraints]),
                         ("junction", [j.name for j in config.junctions])):
        for n in sorted({n for n in names if names.count(n) > 1}):
            problems.append(f"{table}.{n}: the name is used by more than one [[{table}]]; rename one")

    def check_output(ref: str, where: str) -> None:
        sub, dot, port = ref.partition(".")
        if not dot or not port:
            problems.append(f"{where}: {ref!r} is not SUBSYSTEM.OUTPUT")
        elif sub not in subs:
            problems.append(f"{where}: no subsystem named {sub!r} (have: {', '.join(sorted(subs))})")

    for s in config.subsystems:
        for port, link in s.links().items():
            where = f"subsystem.{s.name}.inputs.{port}"
            terms = link.terms()
            n_from = 1 if isinstance(link.from_, str) else len(link.from_)
            if len(terms) != n_from:
                problems.append(f"{where}: 'gain' has {len(terms)} entries for {n_from} sources in 'from'")
            if n_from == 0:
                problems.append(f"{where}: 'from' names no source")
            for src, _ in terms:
                if "." in src:
                    check_output(src, where)
                elif src not in bounds:
                    problems.append(f"{where}: no boundary variable named {src!r} "
                                    f"(have: {', '.join(sorted(bounds)) or 'none'}); "
                                    "name a [[boundary]] or an output as SUBSYSTEM.OUTPUT")
    for c in config.constraints:
        if not c.outputs and not c.boundary:
            problems.append(f"constraint.{c.name}: has no terms; give 'outputs' and/or 'boundary'")
        for ref in c.outputs:
            check_output(ref, f"constraint.{c.name}.outputs")
        for b in c.boundary:
            if b not in bounds:
                problems.append(f"constraint.{c.name}.boundary: no boundary variable named {b!r}")
    if len(config.constraints) != len(config.boundaries):
        problems.append(
            f"there are {len(config.boundaries)} [[boundary]] variables and {len(config.constraints)} "
            "[[constraint]] rows: the coordinator needs exactly one constraint per boundary variable")
    if not config.boundaries and not config.junctions:
        problems.append("no [[boundary]] variable: declare at least one, with a [[constraint]] for it")
    problems += _check_junctions(config)
    run = config.run
    steps = run.t_end / run.dt  # infinite where the quotient overflows (t_end = 1e300, dt = 1e-300)
    if not run.adaptive:
        for key in ("dt_min", "dt_max"):
            if getattr(run, key) is not None:
                problems.append(f"run.{key}: bounds a step that varies; give run.rtol and/or run.atol too (error "
                                "control), or remove it")
        if run.estimator == "doubling":
            problems.append("run.estimator: \"doubling\" redoes every step as two half steps, which only error "
                            "control does; give run.rtol and/or run.atol, or remove it (a fixed step reports the "
                            "free defect estimate)")
        if run.output_interval is not None and steps <= MAX_STEPS:  # else the grid itself is refused, below
            ratio = run.output_interval / run.dt
            if not math.isfinite(ratio):  # the quotient overflows: an interval beyond any t_end of dt's
                problems.append(f"run.output_interval: {run.output_interval:g} s is too many steps of run.dt = "
                                f"{run.dt:g} s to count; give a longer dt")
            elif abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
                problems.append(f"run.output_interval: {run.output_interval:g} s is not a whole number of steps of "
                                f"run.dt = {run.dt:g} s; give a multiple of dt (e.g. "
                                f"{max(1, round(ratio)) * run.dt:g}), or run.rtol / run.atol, under which the "
                                "steps land on every output time")
    else:
        if run.dt_min is not None and run.dt_max is not None and run.dt_min > run.dt_max:
            problems.append(f"run.dt_min: {run.dt_min:g} is larger than run.dt_max = {run.dt_max:g}")
        if run.dt_min is not None and run.dt_min > run.dt:
            problems.append(f"run.dt_min: {run.dt_min:g} is larger than the first step run.dt = {run.dt:g}")
    if not steps <= MAX_STEPS:
        problems.append(f"run.t_end / run.dt: {run.t_end:g} s / {run.dt:g} s is more than 1e9 steps; "
                        "increase dt or shorten t_end")
    return problems


def _check_junctions(config: SystemConfig) -> list[str]:
    """What the file alone says about the junctions (causality needs the subsystems' descriptions)."""
    problems: list[str] = []
    subs = {s.name: s for s in config.subsystems}
    owner: dict[str, str] = {}  # SUBSYSTEM.PORT -> the junction whose bond names it
    seen: set[str] = set()
    for j in config.junctions:
        if j.name in seen:
            continue  # a repeated name is reported as such; its ports would only repeat the news
        seen.add(j.name)
        for b in j.bonds:
            where = f"junction.{j.name}.bond.{b.subsystem}"
            if b.subsystem not in subs:
                problems.append(f"{where}: no subsystem named {b.subsystem!r} (have: {', '.join(sorted(subs))})")
                continue
            ports = [p for p in (b.effort, b.flow, b.displacement, b.momentum) if p is not None]
            if b.effort is None and b.flow is None and (b.displacement is None) == (b.momentum is None):
                problems.append(f"{where}: names no port; give 'effort' and/or 'flow'")
            if b.displacement is not None and j.kind == "common-effort":
                problems.append(f"{where}.displacement: the integral of the flow is compared only at a "
                                "common-flow junction; use 'momentum' (the integral of the effort) here")
            if b.momentum is not None and j.kind == "common-flow":
                problems.append(f"{where}.momentum: the integral of the effort is compared only at a "
                                "common-effort junction; use 'displacement' (the integral of the flow) here")
            for p in ports:
                if ports.count(p) > 1:
                    problems.append(f"{where}: port {p!r} is named twice; each of its ports carries one variable")
                    break
            for p in dict.fromkeys(ports):
                ref = f"{b.subsystem}.{p}"
                if ref in owner:
                    other = owner[ref]
                    problems.append(
                        f"{where}: port {ref} is already a bond of junction {other}" +
                        (" (twice in this junction)" if other == j.name else "") +
                        "; a port is one end of one bond: give each junction its own port of "
                        f"{b.subsystem}, or join the elements at one junction")
                else:
                    owner[ref] = j.name
                if p in subs[b.subsystem].inputs:
                    problems.append(f"subsystem.{b.subsystem}.inputs.{p}: the input is also a bond port of "
                                    f"junction {j.name}, which feeds it; remove one of the two")
    return problems


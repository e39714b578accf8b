"""``cosim fmu``: what cosim_bus.fmi makes of an FMU from its files alone (nothing is loaded or run)."""

from __future__ import annotations

import re
from pathlib import Path

from ..protocol.messages import NAME_RE
from ..subsystem import derivative_name
from .archive import binary_name, check_fmu
from .cosimulation import output_orders
from .model import Chain, ModelDescription, Variable

__all__ = ["inspect_fmu", "subsystem_name"]

_NAME = re.compile(NAME_RE)


def subsystem_name(text: str) -> str:
    """A valid subsystem name made of ``text`` (a model name such as "Van der Pol oscillator")."""
    if _NAME.fullmatch(text):
        return text
    words = re.findall(r"[A-Za-z0-9]+", text)
    name = "".join(w[:1].upper() + w[1:] for w in words) or "FMU"
    if not (name[0].isalpha() or name[0] == "_"):
        name = "FMU" + name
    return name[:64]


def _toml_key(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else '"' + name.replace('"', '\\"') + '"'


def _start_text(v: Variable) -> str:
    if v.start is None:
        return f"{v.name} ({v.fmi_type or v.kind})"
    value = ("true" if v.start else "false") if v.kind == "Boolean" else f"{v.start:g}"
    return f"{v.name} = {value} ({v.fmi_type or v.kind})"


def _chain_text(md: ModelDescription, chain: Chain) -> str:
    y = chain.output
    steps = [f"{derivative_name(y.name, k)} = {lv.text()}" if k or lv.variable.name != y.name else
             f"{y.name} (a {'state' if lv.how == 'state' else 'variable'})" for k, lv in enumerate(chain.levels)]
    if chain.order is None:
        return f"    {y.name}  depends on no input (a source, or recorded or fed to an ordinary link): order 0" + \
            ("" if len(chain.levels) == 1 else f" unless orders = {{ {_toml_key(y.name)} = q }}; " + ", ".join(steps))
    on = f" (depends on {', '.join(chain.inputs)})" if chain.inputs else " (dependencies not declared)"
    if chain.order == 0:
        return f"    {y.name}  relative order 0: {y.name} itself{on}"
    return f"    {y.name}  relative order {chain.order}: " + ", ".join(steps) + on


def inspect_fmu(path: Path, name: str | None = None) -> tuple[str, list[str]]:
    """What cosim_bus.fmi makes of the FMU at ``path``, from its files alone: a report with a ``[[subsystem]]``
    table to start from, and the reasons it would be refused (empty: none)."""
    md, names, problems = check_fmu(path)
    if md is None:
        return "", problems
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                        and n.split("/")[1]})
    kinds = [f"Model Exchange ({md.model_exchange.model_identifier})"] if md.model_exchange else []
    if md.co_simulation:
        kinds.append(f"Co-Simulation ({md.co_simulation.model_identifier})")
    kind = " and ".join(kinds) or "neither Model Exchange nor Co-Simulation"
    # the interface a run would use (fmu_class): Model Exchange where it has its binary, else Co-Simulation;
    # an FMU with no binary for this platform is told as what it is (the problems say why it is refused)
    me = md.model_exchange is not None and (binary_name(md, "ModelExchange") in names or md.co_simulation is None)
    parameters = [_start_text(v) for v in md.variables if v.causality == "parameter"]
    lines = [f"{path.name}: {md.model_name or '?'}, FMI {md.fmi_version} {kind}; binaries: "
             f"{', '.join(platforms) or 'none'}" + (f"; made by {md.generation_tool}" if md.generation_tool else ""),
             f"  inputs: {', '.join(_input_text(v) for v in md.inputs) or 'none'}",
             f"  parameters (set with start = {{ ... }}): {', '.join(parameters)}" if parameters else
             '  parameters: none (no variable of causality "parameter" in modelDescription.xml)']
    states = []
    if md.model_exchange is not None:
        try:
            states = [f"{x.name} = {x.start:g}" if x.start is not None else x.name for x in md.states]
        except ValueError:  # a derivative without its state: among the problems already
            states = []
    if states:
        lines.append(f"  start values of the states (set with start = {{ ... }}): {', '.join(states)}")
    lines.append("  outputs:")
    orders: dict[str, int] = {}
    for y in md.outputs:
        if y.kind != "Real":
            orders[y.name] = 0
            lines.append(f"    {y.name}  {y.kind}: order 0, held over the step")
            continue
        if not me:
            q, how = output_orders(md)[y.name]
            orders[y.name] = q
            lines.append(f"    {y.name}  order {q} (Co-Simulation: " + (
                "the value at the communication point)" if how == "value" else
                f"y .. y^({q}) by {how})" if q else how + ")"))
            continue
        chain = md.chain(y, 2)
        orders[y.name] = chain.order or 0
        lines.append(_chain_text(md, chain))
    for v, why in md.excluded_ports():
        lines.append(f"  not taking part: {v.causality} {v.name!r}: {why}")
    if md.model_exchange is not None:
        events = (f"{md.event_indicators} event indicator{'s' if md.event_indicators != 1 else ''} "
                  '(needs events = "located" or "at-steps")' if md.event_indicators else "no event indicators")
        n = len(md.derivatives)
        lines.append(f"  {n} continuous state{'s' if n != 1 else ''}, {events}; directional derivatives: "
                     f"{'yes' if md.directional_derivatives else 'no'}")
    if md.co_simulation is not None:
        cs = md.co_simulation
        lines.append(f"  Co-Simulation: get/set state {'yes' if cs.get_set_state else 'no'}, output derivatives up "
                     f"to order {cs.max_output_derivative_order}, variable step "
                     f"{'yes' if cs.variable_step else 'no'}")
    params = 'parameters = { integrator = "rk4"' + (', events = "located"' if md.event_indicators else "") + " }" \
        if me else "parameters = { }"
    inputs = ", ".join(f'{_toml_key(v.name)} = "..."' for v in md.inputs)
    lines += ["as a subsystem of a system file:", "  [[subsystem]]",
              f'  name = "{subsystem_name(name or md.model_name or path.stem)}"', f'  source = "{path.name}"',
              f"  {params}", f"  inputs = {{ {inputs} }}" if inputs else "  # (no inputs)",
              "  orders = { " + ", ".join(f"{_toml_key(k)} = {v}" for k, v in orders.items()) + " }" if orders
              else "  # (no outputs)"]
    return "\n".join(lines), problems


def _input_text(v: Variable) -> str:
    if v.kind != "Real":
        return f"{v.name} ({v.kind}, held over the step)"
    if v.discrete:
        return f"{v.name} (discrete, set at step boundaries)"
    return v.name

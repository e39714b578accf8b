"""What cosim_bus.fmi.model makes of model descriptions as modelling tools write them (read and validated
by FMPy; nothing is loaded or run): relative orders from derivatives declared as their own variables with
dependencies, input-free models as sources, ports that cannot take part named with the reason, port names
with dots and brackets, FMI 3.0, Co-Simulation."""

from __future__ import annotations

import pytest

pytest.importorskip("fmpy")

from cosim_bus.fmi.model import read_model_description
from cosim_bus.fmi.report import subsystem_name


def fmi2(variables: list[tuple[str, int, str, str, str, str]], outputs: dict[int, str | None],
         derivatives: dict[int, str | None], me: bool = True, cs: str = "") -> str:
    """An FMI 2.0 model description: variables (name, vr, causality, variability, type element with its
    attributes), ModelStructure's Outputs and Derivatives {index: dependencies}."""
    rows = "\n".join(
        f'<ScalarVariable name="{n}" valueReference="{vr}" causality="{c}" variability="{var}"'
        f'{" initial=" + chr(34) + "exact" + chr(34) if "start=" in t and c not in ("input", "parameter") else ""}>'
        f'<{t}/></ScalarVariable>' for n, vr, c, var, t, _ in variables)

    def unknowns(items: dict[int, str | None]) -> str:
        return "".join(f'<Unknown index="{i}"' + (f' dependencies="{d}"' if d is not None else "") + "/>"
                       for i, d in items.items())

    structure = (f"<Outputs>{unknowns(outputs)}</Outputs>" if outputs else "") + \
        (f"<Derivatives>{unknowns(derivatives)}</Derivatives>" if derivatives else "")
    return ('<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="2.0" modelName="M" '
            'guid="{1}" numberOfEventIndicators="0">'
            + ('<ModelExchange modelIdentifier="m" providesDirectionalDerivative="true"/>' if me else "") + cs
            + f"<ModelVariables>{rows}</ModelVariables><ModelStructure>{structure}</ModelStructure>"
              "</fmiModelDescription>")


# the van der Pol oscillator as the Reference FMUs declare it: der(x0) its own variable depending on x1
VDP = [("x0", 0, "output", "continuous", 'Real start="2"', ""),
       ("der(x0)", 1, "local", "continuous", 'Real derivative="1"', ""),
       ("x1", 2, "output", "continuous", 'Real start="0"', ""),
       ("der(x1)", 3, "local", "continuous", 'Real derivative="3"', ""),
       ("mu", 4, "parameter", "fixed", 'Real start="1"', "")]


def test_derivatives_declared_as_their_own_variables_give_the_order_through_the_flow():
    """A mass driven by a force: x' = v (der(x) its own variable, depending on v), v' = F - x: the order of x
    with respect to F is 2, had as the derivative of der(x) along the flow."""
    md = read_model_description(fmi2(
        [("x", 0, "output", "continuous", 'Real start="1"', ""),
         ("der(x)", 1, "local", "continuous", 'Real derivative="1"', ""),
         ("v", 2, "local", "continuous", 'Real start="0"', ""),
         ("der(v)", 3, "local", "continuous", 'Real derivative="3"', ""),
         ("F", 4, "input", "continuous", 'Real start="0"', "")],
        outputs={1: "1"}, derivatives={2: "3", 4: "1 3 5"}))
    chain = md.chain(md.outputs[0])
    assert chain.order == 2 and chain.inputs == ("F",)
    assert [(lv.how, lv.variable.name, lv.flow) for lv in chain.levels] == [
        ("state", "x", 0), ("variable", "der(x)", 0), ("flow", "der(x)", 1)]
    assert md.problems() == []


def test_an_input_free_model_is_a_source_whatever_its_outputs_depend_on():
    md = read_model_description(fmi2(VDP, outputs={1: "1", 3: "3"}, derivatives={2: "3", 4: "1 3"}))
    assert md.inputs == []
    for y in md.outputs:
        assert md.chain(y).order is None  # never steered: a source, recorded or fed to an ordinary link
    deep = md.chain(md.outputs[0], 2)  # as orders = { x0 = 2 } asks
    assert [(lv.how, lv.variable.name, lv.flow) for lv in deep.levels] == [
        ("state", "x0", 0), ("variable", "der(x0)", 0), ("flow", "der(x0)", 1)]
    assert md.problems() == []


def test_undeclared_dependencies_end_the_chain_where_an_input_may_enter():
    """Without dependencies (allowed by FMI 2.0), a derivative may depend on every input: the chain of an
    alias stops there, as before."""
    md = read_model_description(fmi2(
        [("x", 0, "output", "continuous", 'Real start="1"', ""),
         ("v", 1, "local", "continuous", 'Real start="0"', ""),
         ("der(x)", 1, "local", "continuous", 'Real derivative="1"', ""),
         ("der(v)", 2, "local", "continuous", 'Real derivative="2"', ""),
         ("F", 3, "input", "continuous", 'Real start="0"', "")],
        outputs={1: None}, derivatives={3: None, 4: None}))
    chain = md.chain(md.outputs[0])
    assert chain.order == 2 and [lv.variable.name for lv in chain.levels] == ["x", "v", "der(v)"]


def test_ports_that_cannot_take_part_are_named_with_the_reason_and_tool_names_are_kept():
    md = read_model_description(fmi2(
        [("heater.port.T", 0, "output", "continuous", 'Real', ""),
         ("outputs[1]", 1, "output", "discrete", 'Integer', ""),
         ("on", 2, "output", "discrete", 'Boolean', ""),
         ("label", 3, "output", "discrete", 'String', ""),
         ("gain", 4, "input", "discrete", 'Real start="1"', ""),
         ("u[1]", 5, "input", "continuous", 'Real start="0"', ""),
         ("a b", 6, "input", "continuous", 'Real start="0"', "")],
        outputs={1: "6", 2: None, 3: None, 4: None}, derivatives={}))
    assert [v.name for v in md.outputs] == ["heater.port.T", "outputs[1]", "on"]
    assert [(v.name, v.discrete) for v in md.inputs] == [("gain", True), ("u[1]", False)]
    excluded = {v.name: why for v, why in md.excluded_ports()}
    assert excluded["label"].startswith("a String variable")
    assert excluded["a b"].startswith("its name is not usable as a port name")
    assert md.chain(md.outputs[0]).order == 0 and md.chain(md.outputs[0]).inputs == ("u[1]",)


def test_a_model_name_becomes_a_valid_subsystem_name():
    assert subsystem_name("Van der Pol oscillator") == "VanDerPolOscillator"
    assert subsystem_name("BouncingBall") == "BouncingBall"
    assert subsystem_name("2 tanks") == "FMU2Tanks"
    assert subsystem_name("...") == "FMU"


def test_fmi3_model_exchange_and_co_simulation_are_read():
    xml = ('<?xml version="1.0" encoding="UTF-8"?><fmiModelDescription fmiVersion="3.0" modelName="VanDerPol" '
           'instantiationToken="{8c4e810f-3da3-4a00-8276-176fa3c9f000}">'
           '<ModelExchange modelIdentifier="vdp" providesDirectionalDerivatives="true"/>'
           '<CoSimulation modelIdentifier="vdp" canGetAndSetFMUState="true" maxOutputDerivativeOrder="1"/>'
           '<ModelVariables>'
           '<Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>'
           '<Float64 name="x0" valueReference="1" causality="output" variability="continuous" initial="exact" '
           'start="2"/>'
           '<Float64 name="der(x0)" valueReference="2" causality="local" variability="continuous" derivative="1"/>'
           '<Float64 name="x1" valueReference="3" causality="output" variability="continuous" initial="exact" '
           'start="0"/>'
           '<Float64 name="der(x1)" valueReference="4" causality="local" variability="continuous" derivative="3"/>'
           '<Float64 name="u" valueReference="5" causality="input" variability="continuous" start="0"/>'
           '</ModelVariables><ModelStructure>'
           '<Output valueReference="1" dependencies="1"/><Output valueReference="3" dependencies="3"/>'
           '<ContinuousStateDerivative valueReference="2" dependencies="3"/>'
           '<ContinuousStateDerivative valueReference="4" dependencies="1 3 5"/>'
           '</ModelStructure></fmiModelDescription>')
    md = read_model_description(xml)
    assert (md.major, md.guid, md.model_identifier, md.directional_derivatives) == (
        3, "{8c4e810f-3da3-4a00-8276-176fa3c9f000}", "vdp", True)
    assert md.co_simulation is not None and md.co_simulation.get_set_state
    assert md.co_simulation.max_output_derivative_order == 1
    assert [x.name for x in md.states] == ["x0", "x1"]
    x0, x1 = md.outputs
    assert (md.chain(x0).order, md.chain(x1).order) == (2, 1)
    assert [lv.how for lv in md.chain(x0).levels] == ["state", "variable", "flow"]
    assert [v.kind for v in md.variables] == ["Real"] * 6


@pytest.mark.parametrize("change, message", [
    (('fmiVersion="2.0"', 'fmiVersion="1.0"'), "modelDescription.xml"),
    (('causality="output"', 'causality="outputs"'), "does not validate against the FMI schema"),
    (("<ModelVariables>", "<ModelVariables"), "modelDescription.xml is not valid XML"),
])
def test_what_is_wrong_with_a_model_description_is_said(change, message):
    xml = fmi2(VDP, outputs={1: "1", 3: "3"}, derivatives={2: "3", 4: "1 3"})
    with pytest.raises(ValueError) as exc:
        read_model_description(xml.replace(*change, 1))
    assert message in str(exc.value)

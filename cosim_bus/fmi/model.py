"""What cosim_bus.fmi reads of an FMU's ``modelDescription.xml`` (FMI 2.0 and 3.0), and what it makes of it.

FMPy reads and validates the file (:func:`fmpy.read_model_description`); this module keeps what the
subsystem contract needs: the ports that can take part and those that cannot (with the reason), the
continuous states, and for every output its **chain**, the way y, y', ..., y^(q) are had from the FMU:

* ``state``: the value of a continuous state (an output that is a state, or a derivative that is an alias
  of the next state, as Modelica tools write ``der(s) = v``);
* ``variable``: the value of a variable of the FMU (a derivative declared as its own variable, an output
  that is computed from the states);
* ``flow``: the time derivative along the states' flow of the level below, ``sum_j d(level)/dx_j x_j'``,
  which the model structure's dependencies say exists without the FMU having a variable for it (a
  directional derivative when the FMU provides them, else central differences along the flow).

The relative order q of an output is the first level whose dependencies (``ModelStructure``) include an
input. An output whose levels never reach an input cannot be steered by the coordinator: it is a source or
a recorded output (order ``None`` here), which is fine unless a constraint needs to steer it.

Nothing here loads or runs the FMU.
"""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..protocol.messages import PORT_NAME_RE

__all__ = ["Variable", "Level", "Chain", "Interface", "ModelDescription", "read_model_description",
           "MAX_FLOW_LEVELS", "port_name_problem"]

#: How many levels of a chain may be had by differentiating along the flow (each costs a factor of 2 in
#: evaluations and digits of accuracy); a chain that needs more is refused.
MAX_FLOW_LEVELS = 2

# FMI 3.0 type names and FMI 2.0 ones, to the kind a port of ours is
_KINDS = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer", "Int8": "Integer",
          "UInt8": "Integer", "Int16": "Integer", "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer",
          "Int64": "Integer", "UInt64": "Integer", "Boolean": "Boolean", "Enumeration": "Enumeration",
          "String": "String", "Binary": "Binary", "Clock": "Clock"}

#: A port name as it appears in system files, on the wire and in results (the protocol's ``PortName``).
PORT_NAME = re.compile(PORT_NAME_RE)


def port_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a port's name (None: it can)."""
    if PORT_NAME.fullmatch(name):
        return None
    return ("its name is not usable as a port name (letters, digits and _ . [ ] ( ) ' : - only, starting with "
            "a letter or _, at most 128; results.csv separates columns with commas)")


@dataclass(frozen=True)
class Variable:
    """One model variable (FMI 2.0 ScalarVariable, FMI 3.0 Float64/Int32/... element)."""

    index: int  # 1-based, as FMI 2.0's ModelStructure refers to it
    name: str
    vr: int  # value reference
    causality: str
    variability: str
    kind: str  # Real, Integer, Boolean, Enumeration, String, Binary, Clock
    fmi_type: str = ""  # the FMI type name: Real, Float64, Int32, ...
    start: float | None = None
    derivative: int | None = None  # for der(x): the index of x
    unit: str = ""
    array: bool = False  # an FMI 3.0 array variable

    @property
    def discrete(self) -> bool:
        """Whether the variable changes only at events (discrete or slower variability, or not Real)."""
        return self.kind != "Real" or self.variability in ("discrete", "fixed", "tunable", "constant")


@dataclass(frozen=True)
class Level:
    """How one derivative y^(k) of an output is had from the FMU (see the module docstring)."""

    how: Literal["state", "variable", "flow"]
    variable: Variable  # the state or variable; for "flow": the variable that is differentiated
    flow: int = 0  # "flow": how many times ``variable`` is differentiated along the flow
    depends: frozenset[int] | None = None  # indices of what this level depends on (None: not declared)

    def text(self) -> str:
        if self.how != "flow":
            return self.variable.name
        return f"d{'^' + str(self.flow) if self.flow > 1 else ''}/dt{'^' + str(self.flow) if self.flow > 1 else ''}" \
               f" {self.variable.name} (along the flow)"


@dataclass(frozen=True)
class Chain:
    """The levels y, y', ..., of one output; ``order`` q (None: no level depends on an input)."""

    output: Variable
    levels: tuple[Level, ...]  # y .. y^(q) when order is q; y .. as far as the structure goes when None
    order: int | None
    inputs: tuple[str, ...] = ()  # the inputs y^(q) depends on (empty: not declared)

    @property
    def top(self) -> Level:
        return self.levels[-1]


@dataclass(frozen=True)
class Interface:
    """A ``<ModelExchange>`` or ``<CoSimulation>`` element."""

    model_identifier: str
    directional_derivatives: bool = False
    get_set_state: bool = False
    max_output_derivative_order: int = 0  # Co-Simulation
    variable_step: bool = True  # Co-Simulation: canHandleVariableCommunicationStepSize
    input_derivatives: bool = False  # Co-Simulation FMI 2.0: canInterpolateInputs
    serialize: bool = False  # canSerializeFMUstate


@dataclass(frozen=True)
class ModelDescription:
    """What cosim_bus.fmi reads of an FMU's ``modelDescription.xml``."""

    fmi_version: str
    model_name: str
    guid: str  # FMI 3.0: the instantiation token
    model_exchange: Interface | None
    co_simulation: Interface | None
    event_indicators: int
    variables: tuple[Variable, ...]
    derivatives: tuple[int, ...]  # indices of der(x) in state order (ModelStructure)
    dependencies: Mapping[int, tuple[int, ...] | None]  # index -> indices it depends on (None: not listed)
    tolerance: float | None = None  # DefaultExperiment
    generation_tool: str = ""
    _by_vr: dict[tuple[str, int], Variable] = field(default_factory=dict, repr=False, compare=False)

    @property
    def major(self) -> int:
        return int(self.fmi_version.split(".")[0])

    @property
    def model_identifier(self) -> str:
        """Of the Model Exchange interface ("" if the FMU has none)."""
        return self.model_exchange.model_identifier if self.model_exchange else ""

    @property
    def directional_derivatives(self) -> bool:
        return bool(self.model_exchange and self.model_exchange.directional_derivatives)

    def variable(self, index: int) -> Variable:
        return self.variables[index - 1]

    @property
    def states(self) -> list[Variable]:
        """The continuous states, in the order of the state vector."""
        out = []
        for d in self.derivatives:
            x = self.variable(d).derivative
            if x is None:
                raise ValueError(f"ModelStructure lists {self.variable(d).name!r} as a derivative, but it declares "
                                 "no derivative attribute")
            out.append(self.variable(x))
        return out

    # -- ports --------------------------------------------------------------------------------------
    def _port_problem(self, v: Variable) -> str | None:
        if v.array:
            return "an array variable (its elements cannot be coupled one by one here)"
        if v.kind not in ("Real", "Integer", "Boolean", "Enumeration"):
            return f"a {v.kind} variable (only Real, Integer, Boolean and Enumeration ports take part)"
        return port_name_problem(v.name)

    @property
    def inputs(self) -> list[Variable]:
        """The inputs that take part: Real ones (continuous or discrete), Integer, Boolean, Enumeration."""
        return [v for v in self.variables if v.causality == "input" and self._port_problem(v) is None]

    @property
    def outputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "output" and self._port_problem(v) is None]

    def excluded_ports(self) -> list[tuple[Variable, str]]:
        """The inputs and outputs that cannot take part, each with the reason."""
        return [(v, p) for v in self.variables if v.causality in ("input", "output")
                for p in [self._port_problem(v)] if p is not None]

    # -- chains -------------------------------------------------------------------------------------
    def _depends(self, index: int) -> frozenset[int] | None:
        deps = self.dependencies.get(index)
        return None if deps is None else frozenset(deps)

    def _reaches_input(self, depends: frozenset[int] | None) -> bool:
        if depends is None:  # not declared: it may depend on anything
            return bool(self.inputs)
        return any(self.variable(d).causality == "input" for d in depends)

    def chain(self, output: Variable, deepest: int = 0) -> Chain:
        """The chain of ``output``: its levels up to the first that depends on an input (its relative order),
        or, for an output that never depends on one, y .. y^(deepest)."""
        states = self.states
        by_vr = {x.vr: x for x in states if x.kind == "Real"}
        derivative_of = {x.index: self.variable(d) for x, d in zip(states, self.derivatives)}
        if output.kind == "Real" and output.vr in by_vr:
            x = by_vr[output.vr]
            level = Level("state", x, depends=frozenset({x.index}))
        else:
            level = Level("variable", output, depends=self._depends(output.index))
        levels = [level]
        while True:
            if level.how != "state" and self._reaches_input(level.depends):
                return Chain(output, tuple(levels), len(levels) - 1, self._input_names(level.depends))
            if len(levels) > deepest and not self._may_reach_input(level):
                return Chain(output, tuple(levels[:deepest + 1]), None)
            if len(levels) > len(states) + deepest + 2:  # the structure goes round in circles
                return Chain(output, tuple(levels[:deepest + 1]), None)
            if level.how == "state":
                der = derivative_of[level.variable.index]
                if der.kind == "Real" and der.vr in by_vr:  # an alias of the next state
                    x = by_vr[der.vr]
                    level = Level("state", x, depends=frozenset({x.index}))
                else:
                    level = Level("variable", der, depends=self._depends(der.index))
            else:
                deps: set[int] | None = None if level.depends is None else set(level.depends)
                for d in level.depends or ():
                    if d in derivative_of:
                        more = self._depends(derivative_of[d].index)
                        if more is None:
                            deps = None
                            break
                        deps |= more  # type: ignore[operator]
                level = Level("flow", level.variable, level.flow + 1,
                              None if deps is None else frozenset(deps))
            levels.append(level)

    def _may_reach_input(self, level: Level) -> bool:
        """Whether some higher level of this chain can depend on an input (through the states' derivatives)."""
        if not self.inputs:
            return False
        seen: set[int] = set()
        todo = [level.variable.index] if level.how == "state" else list(level.depends or ())
        state_index = {x.index: i for i, x in enumerate(self.states)}
        if level.depends is None and level.how != "state":
            return True
        while todo:
            d = todo.pop()
            if d in seen:
                continue
            seen.add(d)
            if self.variable(d).causality == "input":
                return True
            if d in state_index:
                more = self._depends(self.derivatives[state_index[d]])
                if more is None:
                    return True
                todo.extend(more)
        return False

    def _input_names(self, depends: frozenset[int] | None) -> tuple[str, ...]:
        if depends is None:
            return ()
        return tuple(self.variable(d).name for d in sorted(depends) if self.variable(d).causality == "input")

    def chain_problem(self, chain: Chain) -> str | None:
        """Why a chain cannot be evaluated (None: it can)."""
        flows = sum(1 for lv in chain.levels if lv.how == "flow")
        if flows > MAX_FLOW_LEVELS:
            return (f"output {chain.output.name!r}: y^({len(chain.levels) - 1}) would take {flows} derivatives along "
                    f"the flow of a variable the FMU does not expose (at most {MAX_FLOW_LEVELS}); export the "
                    "derivatives as variables")
        return None

    def problems(self, kind: Literal["ModelExchange", "CoSimulation"] = "ModelExchange") -> list[str]:
        """What the model description alone shows cannot work (empty: nothing)."""
        out = []
        if kind == "ModelExchange":
            for y in self.outputs:
                problem = self.chain_problem(self.chain(y))
                if problem:
                    out.append(problem)
        return out


def _number(raw: Any, kind: str) -> float | None:
    if raw is None or kind in ("String", "Binary", "Clock"):
        return None
    text = str(raw).strip()
    if kind == "Boolean":
        return float(text in ("true", "1"))
    try:
        return float(text.split()[0]) if text else None  # FMI 3.0 arrays: the first start value
    except ValueError:
        return None


def read_model_description(source: str | bytes | Path) -> ModelDescription:
    """Read and validate (with FMPy) the model description of an FMU file, or the text of a
    ``modelDescription.xml``; ``ValueError`` saying what is wrong or unsupported."""
    import xml.etree.ElementTree as ET

    import fmpy

    if isinstance(source, Path) or (isinstance(source, str) and source.endswith(".fmu")):
        try:
            with zipfile.ZipFile(source) as z:
                data = z.read("modelDescription.xml")
        except (zipfile.BadZipFile, OSError):
            raise ValueError("it is not an FMU (not a zip archive)") from None
        except KeyError:
            raise ValueError("it holds no modelDescription.xml") from None
    else:
        data = source.encode() if isinstance(source, str) else source
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("modelDescription.xml", data)
    archive.seek(0)
    try:
        md = fmpy.read_model_description(archive, validate=True)
    except fmpy.model_description.ValidationError as exc:
        problems = [str(p).strip() for p in exc.problems][:5]
        raise ValueError("modelDescription.xml does not validate against the FMI schema: " + "; ".join(problems)
                         ) from None
    except Exception as exc:
        text = str(exc).strip() or type(exc).__name__
        if "Unsupported FMI version" in text:
            version = text.rsplit(":", 1)[-1].strip()
            raise ValueError(f"the FMU is FMI {version}, which cosim_bus.fmi cannot load (FMI 2.0 and 3.0 are "
                             "supported)") from None
        if type(exc).__name__ == "XMLSyntaxError":
            raise ValueError(f"modelDescription.xml is not valid XML: {text}") from None
        raise ValueError(f"modelDescription.xml could not be read: {text}") from None
    extra: dict[str, dict[str, str]] = {}
    for element in ET.fromstring(data):  # what FMPy does not keep (FMI 3.0's providesDirectionalDerivatives)
        if element.tag in ("ModelExchange", "CoSimulation"):
            extra[element.tag] = dict(element.attrib)
    return _ours(md, extra)


def _ours(md: Any, extra: Mapping[str, Mapping[str, str]]) -> ModelDescription:
    version = md.fmiVersion or ""
    if not (version.startswith("2.") or version.startswith("3.")):
        raise ValueError(f"the FMU is FMI {version or '(no version)'}, which cosim_bus.fmi cannot load (FMI 2.0 "
                         "and 3.0 are supported)")
    index = {id(v): i for i, v in enumerate(md.modelVariables, start=1)}
    variables = []
    for i, v in enumerate(md.modelVariables, start=1):
        kind = _KINDS.get(v.type, v.type or "")
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None and
                          getattr(v.declaredType, "unit", None) else "") or ""
        variables.append(Variable(index=i, name=v.name, vr=int(v.valueReference), causality=v.causality or "local",
                                  variability=v.variability or "continuous", kind=kind, fmi_type=v.type or "",
                                  start=_number(v.start, kind),
                                  derivative=index.get(id(v.derivative)) if v.derivative is not None else None,
                                  unit=unit, array=bool(v.dimensions or (v.shape and v.shape != ()))))
    dependencies: dict[int, tuple[int, ...] | None] = {}
    derivatives = []
    for section in ("outputs", "derivatives"):
        for unknown in getattr(md, section):
            i = index[id(unknown.variable)]
            deps = unknown.dependencies
            dependencies[i] = None if deps is None else tuple(index[id(d)] for d in deps)
            if section == "derivatives":
                derivatives.append(i)

    def interface(element: Any, cs: bool) -> Interface | None:
        if element is None:
            return None
        attributes = extra.get("CoSimulation" if cs else "ModelExchange", {})
        return Interface(model_identifier=element.modelIdentifier or "",
                         directional_derivatives=bool(element.providesDirectionalDerivative) or
                         attributes.get("providesDirectionalDerivatives") in ("true", "1"),
                         get_set_state=bool(element.canGetAndSetFMUstate),
                         max_output_derivative_order=int(getattr(element, "maxOutputDerivativeOrder", 0) or 0) if cs
                         else 0,
                         variable_step=bool(getattr(element, "canHandleVariableCommunicationStepSize", True)) if cs
                         else True,
                         input_derivatives=bool(getattr(element, "canInterpolateInputs", False)) if cs else False,
                         serialize=bool(getattr(element, "canSerializeFMUstate", False)))

    tolerance = None
    if md.defaultExperiment is not None and md.defaultExperiment.tolerance is not None:
        tolerance = float(md.defaultExperiment.tolerance)
    n_ev = int(md.numberOfEventIndicators or 0)
    if version.startswith("3.") and md.eventIndicators:
        n_ev = len(md.eventIndicators)
    return ModelDescription(fmi_version=version, model_name=md.modelName or "", guid=md.guid or "",
                            model_exchange=interface(md.modelExchange, False),
                            co_simulation=interface(md.coSimulation, True), event_indicators=n_ev,
                            variables=tuple(variables), derivatives=tuple(derivatives), dependencies=dependencies,
                            tolerance=tolerance, generation_tool=md.generationTool or "")

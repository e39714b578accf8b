"""SSP (System Structure and Parameterization) files as the structure of a system.

A system file may name an ``.ssp`` archive::

    ssp = "plant.ssp"          # relative to the system file

    [run]
    dt = 0.05
    t_end = 6.0

    [[subsystem]]              # optional: what the SSP does not say, by component name
    name = "mass"
    parameters = { integrator = "rk4" }

    [[boundary]]
    name = "force"             # the system connector of that name feeds what it is connected to

    [[constraint]]
    ...

FMPy reads (and validates) its ``SystemStructure.ssd``. Each FMU component becomes a ``[[subsystem]]``
served from its FMU (extracted once into a cache folder named by the archive's content); each connection
into a component's input becomes an ordinary link (with its linear transformation as gain and offset); a
connection from a connector of the system itself comes from the boundary variable of that name; parameter
values bound to a component (inline or in ``.ssv`` files of the archive) become its start values. What the
system file says of a component (its parameters, inputs, orders) is added to, or overrides, what the SSP
says. Constraints and junctions, which SSP cannot express, are the system file's.

Not read: nested systems, signal dictionaries, parameter mappings (refused, saying so).
"""

from __future__ import annotations

import hashlib
import re
import tempfile
import zipfile
from pathlib import Path, PurePosixPath
from typing import Any

from ..errors import ConfigError
from ..protocol.messages import NAME_RE

__all__ = ["expand_ssp", "SSP_CACHE"]

#: Where the FMUs of SSP archives are extracted, one folder per archive content.
SSP_CACHE = Path(tempfile.gettempdir()) / "cosim-ssp"

_NAME = re.compile(NAME_RE)
_MAX_COMPONENTS = 1024


def expand_ssp(raw: dict[str, Any], base_dir: Path) -> dict[str, Any]:
    """``raw`` (a parsed system file with an ``ssp`` key) with the SSP's components and connections as
    subsystems and links; ConfigError listing what is wrong with the archive."""
    where = raw.get("ssp")
    if not isinstance(where, str) or not where:
        raise ConfigError("ssp: give the path of an .ssp file (relative to the system file), e.g. ssp = \"plant.ssp\"")
    path = Path(where)
    if not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"ssp: {path} does not exist")
    try:
        from fmpy.ssp.ssd import read_ssd, validate_tree
        from lxml import etree
    except ImportError:
        raise ConfigError("ssp: reading SSP files needs FMPy: pip install 'cosim-bus[fmi]'") from None
    try:
        with zipfile.ZipFile(path) as z:
            data = z.read("SystemStructure.ssd")
    except zipfile.BadZipFile:
        raise ConfigError(f"ssp: {path.name} is not an SSP archive (not a zip file)") from None
    except KeyError:
        raise ConfigError(f"ssp: {path.name} holds no SystemStructure.ssd") from None
    try:  # validated here, from the bytes, so that a file that does not validate leaves nothing open
        validate_tree(etree.fromstring(data), "SystemStructureDescription.xsd")
        ssd = read_ssd(str(path), validate=False)
    except Exception as exc:  # FMPy raises bare Exception for a file that does not validate
        text = " ".join(str(exc).split())
        raise ConfigError(f"ssp: {path.name}: {text[:600]}") from None
    system = ssd.system
    problems: list[str] = []
    components = [e for e in system.elements if type(e).__name__ == "Component"]
    others = [e for e in system.elements if type(e).__name__ != "Component"]
    for e in others:
        problems.append(f"ssp: {path.name}: element {e.name!r} is a {type(e).__name__}, which cosim-bus does not "
                        "read (nested systems and signal dictionaries: flatten them into FMU components)")
    if len(components) > _MAX_COMPONENTS:
        problems.append(f"ssp: {path.name} has {len(components)} components; at most {_MAX_COMPONENTS}")
    if problems:
        raise ConfigError(problems)
    folder = _extract(path)
    own = {s.get("name"): s for s in raw.get("subsystem", []) if isinstance(s, dict)}
    boundaries = {b.get("name") for b in raw.get("boundary", []) if isinstance(b, dict)}
    tables: dict[str, dict[str, Any]] = {}
    for c in components:
        if not _NAME.fullmatch(c.name or ""):
            problems.append(f"ssp: component {c.name!r} cannot be a subsystem name (letters, digits, _ and -, "
                            "starting with a letter); rename it in the SSP")
            continue
        source = PurePosixPath(c.source or "")
        if source.suffix.lower() != ".fmu" or source.is_absolute() or ".." in source.parts:
            problems.append(f"ssp: component {c.name!r}: its source {c.source!r} is not an FMU inside the archive "
                            "(cosim-bus takes FMU components from the archive's resources)")
            continue
        fmu = folder / source
        if not fmu.is_file():
            problems.append(f"ssp: component {c.name!r}: {c.source} is not in {path.name}")
            continue
        table: dict[str, Any] = {"name": c.name, "source": str(fmu), "parameters": {}, "inputs": {}}
        start = _start_values(c, problems)
        if start:
            table["parameters"]["start"] = start
        tables[c.name] = table
    kinds = {(None, c.name): c.kind for c in system.connectors}
    kinds.update({(e.name, c.name): c.kind for e in components for c in e.connectors})
    transforms = _transformations(path)
    for k in system.connections:
        a, b = (k.startElement, k.startConnector), (k.endElement, k.endConnector)
        # the kinds give the direction (SSP's start and end do not): into a component's input, or from the
        # system's input into a component's input; what flows into the system's outputs is recorded anyway
        into = [e for e in (a, b) if e[0] is not None and kinds.get(e) == "input"]
        if len(into) != 1:
            if not any(e[0] is None and kinds.get(e) == "output" for e in (a, b)):
                problems.append(f"ssp: the connection {_end(a)} - {_end(b)} joins no output to one input "
                                f"(connector kinds {kinds.get(a)!r} and {kinds.get(b)!r})")
            continue
        target = into[0]
        origin_end = b if target == a else a
        end = tables.get(target[0])
        if end is None:
            continue  # a component refused above
        if origin_end[0] is None:
            if origin_end[1] not in boundaries:
                problems.append(f"ssp: the system connector {origin_end[1]!r} feeds {_end(target)}: declare "
                                f"[[boundary]] name = \"{origin_end[1]}\" to own it")
                continue
            origin = origin_end[1]
        else:
            origin = _end(origin_end)
        t = transforms.get((k.startElement, k.startConnector, k.endElement, k.endConnector))
        end["inputs"][target[1]] = origin if t is None else {"from": origin, "gain": t[0], "offset": t[1]}
    if problems:
        raise ConfigError(problems)
    out = dict(raw)
    merged = []
    for name, table in tables.items():
        mine = own.pop(name, None)
        if mine is not None:
            parameters = {**table["parameters"], **mine.get("parameters", {})}
            if "start" in table["parameters"] and isinstance(mine.get("parameters", {}).get("start"), dict):
                parameters["start"] = {**table["parameters"]["start"], **mine["parameters"]["start"]}
            table = {**table, **mine, "parameters": parameters,
                     "inputs": {**table["inputs"], **mine.get("inputs", {})}}
        merged.append(table)
    out["subsystem"] = merged + [s for s in raw.get("subsystem", []) if not isinstance(s, dict)
                                 or s.get("name") in own]
    return out


def _end(end: tuple[str | None, str]) -> str:
    return f"{end[0]}.{end[1]}" if end[0] is not None else f"(system).{end[1]}"


def _transformations(path: Path) -> dict[tuple[str | None, ...], tuple[float, float]]:
    """The linear transformations of the connections, by (startElement, startConnector, endElement,
    endConnector): (factor, offset)."""
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    out: dict[tuple[str | None, ...], tuple[float, float]] = {}
    for connection in root.iter():
        if not connection.tag.endswith("}Connection"):
            continue
        for child in connection:
            if child.tag.endswith("}LinearTransformation"):
                key = tuple(connection.get(a) for a in ("startElement", "startConnector", "endElement",
                                                         "endConnector"))
                try:
                    out[key] = (float(child.get("factor", "1")), float(child.get("offset", "0")))
                except ValueError:
                    raise ConfigError(f"ssp: {path.name}: a LinearTransformation has a factor or offset that is "
                                      "not a number") from None
    return out


def _extract(path: Path) -> Path:
    """The archive extracted into :data:`SSP_CACHE`, once per content."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    folder = SSP_CACHE / f"{path.stem}-{digest}"
    done = folder / ".complete"
    if not done.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(path) as z:
            for member in z.namelist():
                target = PurePosixPath(member)
                if target.is_absolute() or ".." in target.parts:
                    raise ConfigError(f"ssp: {path.name} holds a file outside the archive's folder: {member!r}")
            z.extractall(folder)
        done.write_text(path.name)
    return folder


def _start_values(component: Any, problems: list[str]) -> dict[str, float | int | bool]:
    """The parameter values bound to a component, as start values."""
    out: dict[str, float | int | bool] = {}
    for binding in component.parameterBindings:
        if binding.parameterMapping:
            problems.append(f"ssp: component {component.name!r}: parameter mappings are not read; bind the "
                            "values to the FMU's own variable names")
        prefix = binding.prefix or ""
        for parameter_set in binding.parameterValues:
            for p in parameter_set.parameters:
                name = p.name[len(prefix):] if prefix and p.name.startswith(prefix) else p.name
                try:
                    if p.type == "Real":
                        out[name] = float(p.value)
                    elif p.type in ("Integer", "Enumeration"):
                        out[name] = int(p.value)
                    elif p.type == "Boolean":
                        out[name] = p.value in ("true", "1")
                    else:
                        problems.append(f"ssp: component {component.name!r}: parameter {p.name!r} is a {p.type}, "
                                        "which cannot be a start value here")
                except (TypeError, ValueError):
                    problems.append(f"ssp: component {component.name!r}: parameter {p.name!r} has the value "
                                    f"{p.value!r}, which is not a {p.type}")
    return out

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
served from its FMU (extracted once into a folder of :func:`cache_root` named by the archive's content);
each connection into a component's input becomes an ordinary link (with its linear transformation as gain
and offset); a connection from a connector of the system itself comes from the boundary variable of that
name; parameter values bound to a component (inline or in ``.ssv`` files of the archive) become its start
values. What the system file says of a component (its parameters, inputs, orders) is added to, or
overrides, what the SSP says. Constraints and junctions, which SSP cannot express, are the system file's.

Not read: nested systems, signal dictionaries, parameter mappings (refused, saying so).

The archive is unpacked within the bounds of :class:`cosim_bus.fmi.archive.Limits` (``COSIM_MAX_*``). The
cache is private and checked before each use: a folder that is not this user's alone, or whose ``.complete``
marker does not hold the SHA-256 of the archive, is never used; the archive is extracted afresh beside it
and renamed into place once complete, so the cache holds no partial or refused extraction.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import secrets
import shutil
import stat
import sys
import tempfile
import zipfile
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from ..protocol.messages import NAME_RE

if TYPE_CHECKING:
    from ..fmi.archive import Limits

__all__ = ["expand_ssp", "cache_root"]

log = logging.getLogger(__name__)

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
    from ..fmi.archive import Limits, check_archive, read_member

    limits = Limits.from_environment()
    try:  # its headers checked before FMPy reads anything of it
        with zipfile.ZipFile(path) as z:
            check_archive(z, f"ssp: {path.name}", limits)
            data = read_member(z, "SystemStructure.ssd", f"ssp: {path.name}", limits)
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
    folder = _extract(path, limits)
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
    transforms = _transformations(path, data)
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


def _transformations(path: Path, ssd: bytes) -> dict[tuple[str | None, ...], tuple[float, float]]:
    """The linear transformations of the connections in the SSD ``ssd`` (of ``path``), by (startElement,
    startConnector, endElement, endConnector): (factor, offset)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(ssd)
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


_MARKER = ".complete"


def cache_root() -> Path:
    """The private folder SSP archives are extracted into, one folder per archive content, made and checked
    here: ``$COSIM_CACHE_DIR/ssp`` when that is set, else ``$XDG_CACHE_HOME/cosim-bus/ssp`` (or
    ``~/.cache/cosim-bus/ssp``), else ``<temp>/cosim-bus-<uid>/ssp``.

    Every folder made on the way is 0700; an existing one must be this user's and not writable by group or
    others (and is made 0700). One that is not is passed over, saying so; ConfigError when none is left, or
    when ``COSIM_CACHE_DIR``'s is not.
    """
    explicit = os.environ.get("COSIM_CACHE_DIR", "").strip()
    if explicit:
        top = Path(explicit).expanduser()
        refused = _make_private(top, top / "ssp")
        if refused is not None:
            raise ConfigError(f"ssp: COSIM_CACHE_DIR={explicit} cannot hold the SSP cache: {refused[0]}: "
                              f"{refused[1]}; give a folder that only you can write into")
        return top / "ssp"
    tops = []
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    try:
        tops.append((Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache") / "cosim-bus")
    except (RuntimeError, KeyError):  # no home folder
        pass
    user = os.getuid() if sys.platform != "win32" else "user"
    tops.append(Path(tempfile.gettempdir()) / f"cosim-bus-{user}")
    problems = []
    for top in tops:
        refused = _make_private(top, top / "ssp")
        if refused is None:
            return top / "ssp"
        log.warning("ssp: ignored the cache folder %s: %s", *refused)
        problems.append(f"{refused[0]}: {refused[1]}")
    raise ConfigError(f"ssp: no private folder can hold the SSP cache ({'; '.join(problems)}); set COSIM_CACHE_DIR "
                      "to a folder that only you can write into")


def _make_private(top: Path, root: Path) -> tuple[Path, str] | None:
    """Make ``top`` and ``root`` inside it private folders of this user (missing folders made 0700, those above
    ``top`` too; an existing one of this user's that others can only read made 0700); the folder that cannot
    be, and why (None: done)."""
    from ..fmi.archive import private_folder_problem

    for folder in (top, root):
        missing = []
        here = folder
        while not os.path.lexists(here) and here != here.parent:
            missing.append(here)
            here = here.parent
        try:
            for made in reversed(missing):
                try:
                    os.mkdir(made, 0o700)
                except FileExistsError:  # made meanwhile: checked below like any other
                    continue
                os.chmod(made, 0o700)  # the umask may have taken more than group and other
        except OSError as exc:
            return folder, f"it cannot be made ({exc.strerror or exc})"
        why = private_folder_problem(folder)
        if why is not None:
            return folder, why
        if sys.platform != "win32" and stat.S_IMODE(os.lstat(folder).st_mode) != 0o700:
            os.chmod(folder, 0o700)  # this user's, no link (just seen), and only readable by others
    return None


def _remove(path: Path) -> None:
    """Remove ``path``, a folder or a link, as far as this user may."""
    if os.path.islink(path) or not os.path.isdir(path):
        path.unlink(missing_ok=True)
    else:
        shutil.rmtree(path, ignore_errors=True)


def _cache_problem(folder: Path, digest: str) -> str | None:
    """Why the cache folder ``folder`` cannot be used for the archive of SHA-256 ``digest`` (None: it can): it,
    or anything in it, is not this user's alone (lstat: no link is followed), or its marker does not hold
    ``digest``."""
    from ..fmi.archive import private_folder_problem

    why = private_folder_problem(folder)
    if why is not None:
        return why
    unreadable: list[OSError] = []
    for base, dirs, files in os.walk(folder, onerror=unreadable.append):
        for name in dirs + files:
            entry = Path(base) / name
            st = os.lstat(entry)
            inside = entry.relative_to(folder).as_posix()
            if stat.S_ISLNK(st.st_mode):
                return f"{inside} in it is a symbolic link"
            if sys.platform != "win32" and st.st_uid != os.getuid():
                return f"{inside} in it belongs to user id {st.st_uid}, not to you ({os.getuid()})"
            if sys.platform != "win32" and st.st_mode & 0o022:
                return f"others can write into {inside} in it (mode {stat.S_IMODE(st.st_mode):03o})"
    if unreadable:
        return f"it cannot be read ({unreadable[0].strerror})"
    try:
        with (folder / _MARKER).open("rb") as f:
            mark = f.read(200).decode("ascii", errors="replace").strip()
    except FileNotFoundError:
        return f"it has no {_MARKER} marker (an extraction that did not finish)"
    except OSError as exc:
        return f"its {_MARKER} marker cannot be read ({exc.strerror})"
    if mark != f"sha256:{digest}":
        return f"its {_MARKER} marker does not hold the SHA-256 of the archive (stale or swapped)"
    return None


def _extract(path: Path, limits: Limits) -> Path:
    """The archive extracted into its folder of :func:`cache_root`, once per content: a folder there that
    cannot be used (:func:`_cache_problem`) is said so and replaced, and an extraction is complete before it
    takes the folder's name (extracted beside it, renamed when done; removed if refused or cut short)."""
    from ..fmi.archive import unpack

    with path.open("rb") as f:
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    root = cache_root()
    folder = root / f"{path.stem}-{digest[:16]}"
    if os.path.lexists(folder):
        why = _cache_problem(folder, digest)
        if why is None:
            return folder
        log.warning("ssp: ignored the cache folder %s: %s; %s is extracted afresh", folder, why, path.name)
    fresh = Path(tempfile.mkdtemp(prefix=f".{path.stem}-", suffix=".partial", dir=root))
    try:
        with zipfile.ZipFile(path) as z:
            unpack(z, fresh, f"ssp: {path.name}", limits)
        fd = os.open(fresh / _MARKER, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as f:
            f.write(f"sha256:{digest}\n")
        if os.path.lexists(folder):
            # the folder ignored above, renamed within the root (moving a folder elsewhere would need the right
            # to write into it) and removed as far as it can be
            aside = root / f".ignored-{folder.name}-{secrets.token_hex(4)}"
            try:
                os.rename(folder, aside)
            except FileNotFoundError:  # gone meanwhile
                pass
            else:
                _remove(aside)
        try:
            os.rename(fresh, folder)
        except OSError:  # another run of this user's put the same extraction in place meanwhile
            if not os.path.lexists(folder) or _cache_problem(folder, digest) is not None:
                raise
    finally:
        shutil.rmtree(fresh, ignore_errors=True)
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

"""Find a supplier's class from a target string: ``path/to/file.py:Class``, ``package.module:Class``, or
``path/to/part.fmu`` (an FMI 2.0 or 3.0 FMU, served by :func:`cosim_bus.fmi.fmu_class`)."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..subsystem import Subsystem

__all__ = ["load_class", "bind_parameters", "parameter_names"]


def load_class(target: str, base_dir: Path | None = None, field: str = "source") -> type[Subsystem]:
    """Import the :class:`Subsystem` subclass named by ``target``.

    A path is resolved against ``base_dir`` (the system file's folder) when it is relative.

    Raises
    ------
    ConfigError
        Naming ``field`` when the file, module or class cannot be found or is not a Subsystem.
    """
    if target.lower().endswith(".fmu"):
        return _fmu_class(target, base_dir, field)
    location, sep, cls_name = target.rpartition(":")
    if not sep or not location or not cls_name:
        raise ConfigError(f"{field}: {target!r} is not of the form 'path/to/file.py:Class', 'module:Class' or "
                          "'path/to/part.fmu'")
    if location.endswith(".py") or "/" in location or "\\" in location:
        path = _existing_file(location, base_dir, field, target)
        digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
        mod_name = f"cosim_supplier_{path.stem}_{digest}"
        module = sys.modules.get(mod_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(mod_name, path)
            if spec is None or spec.loader is None:
                raise ConfigError(f"{field}: cannot import {path}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[mod_name]
                raise ConfigError(f"{field}: importing {path} failed: {type(exc).__name__}: {exc}") from exc
    else:
        try:
            module = importlib.import_module(location)
        except ImportError as exc:
            raise ConfigError(f"{field}: cannot import module {location!r}: {exc}") from exc
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise ConfigError(f"{field}: {location} has no class {cls_name!r}")
    if not (inspect.isclass(cls) and issubclass(cls, Subsystem)):
        raise ConfigError(f"{field}: {target!r} is not a subclass of cosim_bus.Subsystem")
    return cls


def _existing_file(location: str, base_dir: Path | None, field: str, target: str) -> Path:
    """``location`` resolved against ``base_dir`` when relative; ConfigError if no such file."""
    path = Path(location)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    path = path.resolve()
    if not path.is_file():
        raise ConfigError(f"{field}: file {path} does not exist (from {target!r})")
    return path


def _fmu_class(target: str, base_dir: Path | None, field: str) -> type[Subsystem]:
    """A :class:`cosim_bus.fmi.FMU` subclass bound to the FMU file ``target`` (its parameters: the rest).

    What its files alone show cannot work (see ``cosim fmu``) is refused here, before any process starts.
    """
    from ..fmi import check_fmu, fmu_class, needs_fmpy

    path = _existing_file(target, base_dir, field, target)
    missing = needs_fmpy()
    if missing:
        raise ConfigError(f"{field}: {path.name}: {missing}")
    md, names, problems = check_fmu(path)
    if md is None or problems:
        raise ConfigError([f"{field}: {path.name}: {p}" for p in problems])
    return fmu_class(path, md, names)


def parameter_names(cls: type[Subsystem]) -> list[str]:
    """The keyword parameters the class's constructor accepts."""
    sig = inspect.signature(cls.__init__)
    return [n for n, p in sig.parameters.items() if n != "self" and p.kind in
            (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)]


def bind_parameters(cls: type[Subsystem], parameters: Mapping[str, Any]) -> list[str]:
    """Problems with ``parameters`` for ``cls`` (unknown names), empty when they can be passed."""
    sig = inspect.signature(cls.__init__)
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values()):
        return []
    known = parameter_names(cls)
    return [
        f"unknown parameter {name!r}; {cls.__name__} accepts: {', '.join(known) or '(none)'}"
        for name in parameters
        if name not in known
    ]

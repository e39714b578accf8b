"""The FMU file: what its files show (without loading anything), and an instance of it in a directory of its
own (two instances never share the library's globals)."""

from __future__ import annotations

import platform
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Literal

from .instance import Instance, LogBook
from .model import ModelDescription, read_model_description

__all__ = ["platform_folder", "binary_name", "check_fmu", "open_instance", "Kind"]

Kind = Literal["ModelExchange", "CoSimulation"]


def platform_folder(fmi_version: int = 2) -> tuple[str, str]:
    """The binaries folder of this platform for an FMI version, and the library suffix (FMI 2.0:
    ``linux64``; FMI 3.0: ``x86_64-linux``)."""
    system = platform.system()
    suffix = ".dll" if system == "Windows" else ".dylib" if system == "Darwin" else ".so"
    if fmi_version >= 3:
        machine = platform.machine().lower()
        arch = {"amd64": "x86_64", "arm64": "aarch64"}.get(machine, machine)
        return f"{arch}-{ {'Windows': 'windows', 'Darwin': 'darwin'}.get(system, 'linux')}", suffix
    bits = "64" if sys.maxsize > 2**32 else "32"
    return {"Windows": f"win{bits}", "Darwin": f"darwin{bits}"}.get(system, f"linux{bits}"), suffix


def binary_name(md: ModelDescription, kind: Kind) -> str:
    interface = md.model_exchange if kind == "ModelExchange" else md.co_simulation
    folder, suffix = platform_folder(md.major)
    return f"binaries/{folder}/{interface.model_identifier if interface else '?'}{suffix}"


def check_fmu(path: Path) -> tuple[ModelDescription | None, list[str], list[str]]:
    """The model description of the FMU at ``path``, the names of its files, and what its files alone show
    cannot work at all (each to be read after the file's name; empty: nothing). Nothing is loaded or run."""
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
    except (zipfile.BadZipFile, OSError):
        return None, [], ["it is not an FMU (not a zip archive)"]
    if "modelDescription.xml" not in names:
        return None, names, ["it holds no modelDescription.xml"]
    try:
        md = read_model_description(path)
    except ValueError as exc:
        return None, names, [str(exc)]
    problems = []
    interfaces: tuple[tuple[Kind, object], ...] = (("ModelExchange", md.model_exchange),
                                                   ("CoSimulation", md.co_simulation))
    kinds: list[Kind] = [k for k, i in interfaces if i is not None]
    if not kinds:
        problems.append("it has neither a <ModelExchange> nor a <CoSimulation> element")
    elif not any(binary_name(md, k) in names for k in kinds):
        have = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        problems.append(f"it has no binary for this platform ({' or '.join(binary_name(md, k) for k in kinds)}); "
                        f"it has: {', '.join(have) or 'no binaries'}")
    if not md.outputs:
        problems.append("it has no output that can take part (Real, Integer, Boolean or Enumeration)")
    if md.model_exchange is not None and binary_name(md, "ModelExchange") in names:
        try:
            arrays = [x.name for x in md.states if x.array]
            if arrays:
                problems.append(f"its continuous states {', '.join(arrays)} are arrays, which cosim_bus.fmi does "
                                "not integrate (an FMI 3.0 array state)")
            problems += md.problems("ModelExchange")
        except ValueError as exc:  # a derivative without its state
            problems.append(str(exc))
    return md, names, problems


def open_instance(path: Path, md: ModelDescription, kind: Kind) -> Instance:
    """Extract the FMU at ``path`` into a new directory and instantiate it (``ValueError`` saying why not)."""
    from . import fmi2, fmi3

    directory = Path(tempfile.mkdtemp(prefix="cosim-fmu-"))
    try:
        with zipfile.ZipFile(path) as z:
            z.extractall(directory)
        binary = directory / binary_name(md, kind)
        if not binary.is_file():
            raise ValueError(f"{path.name} has no {kind} binary for this platform ({binary_name(md, kind)})")
        cls = {(2, "ModelExchange"): fmi2.Model2, (2, "CoSimulation"): fmi2.Slave2,
               (3, "ModelExchange"): fmi3.Model3, (3, "CoSimulation"): fmi3.Slave3}[md.major, kind]
        return cls(path, md, directory, LogBook(path.stem))
    except BaseException:
        import shutil

        shutil.rmtree(directory, ignore_errors=True)
        raise

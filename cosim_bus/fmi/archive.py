"""The FMU file: what its files show (without loading anything), and an instance of it in a directory of its
own (two instances never share the library's globals).

Every archive cosim-bus unpacks (an FMU here, an SSP in ``config/ssp.py``) is held to :class:`Limits`: what it
unpacks to in all, each large member's compression ratio, and the size of a description read into memory.
They are checked from the zip's headers before anything is read, and again while the bytes are copied (the
count decides, not the header). What is written is the user's alone: folders 0700, files 0600, whatever the
umask.
"""

from __future__ import annotations

import os
import platform
import stat
import sys
import tempfile
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import IO, Literal

from ..errors import ConfigError
from .instance import Instance, LogBook
from .model import ModelDescription, read_model_description

__all__ = ["platform_folder", "binary_name", "check_fmu", "open_instance", "Kind", "Limits", "check_archive",
           "read_member", "unpack", "private_folder_problem"]

Kind = Literal["ModelExchange", "CoSimulation"]

_MiB = 1 << 20

# what zipfile raises for a member it cannot unpack: a wrong CRC or a cut stream, bad deflate data, an unknown
# compression method, a password
_UNREADABLE = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError)


@dataclass(frozen=True)
class Limits:
    """How far an archive may unpack; each bound is raised (or lowered) by the environment variable named.

    Attributes
    ----------
    unpacked
        Bytes of all members together (``COSIM_MAX_UNPACKED_BYTES``; default 2 GiB).
    ratio
        Unpacked over compressed size of one member of more than ``ratio_above`` bytes (``COSIM_MAX_RATIO``;
        default 200).
    description
        Bytes of a description read into memory, ``modelDescription.xml`` or ``SystemStructure.ssd``
        (``COSIM_MAX_DESCRIPTION_BYTES``; default 128 MiB).
    ratio_above
        Members of at most this many bytes unpacked are not held to the ratio (1 MiB).
    """

    unpacked: int = 2 << 30
    ratio: float = 200.0
    description: int = 128 * _MiB
    ratio_above: int = _MiB

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None) -> Limits:
        """The defaults, with what ``COSIM_MAX_UNPACKED_BYTES``, ``COSIM_MAX_RATIO`` and
        ``COSIM_MAX_DESCRIPTION_BYTES`` say instead; ConfigError naming a variable that is not a number >= 1."""
        env = os.environ if environ is None else environ
        default = cls()
        problems: list[str] = []

        def read(name: str, whole: bool, fallback: float) -> float:
            text = env.get(name, "").strip()
            if not text:
                return fallback
            try:
                value = float(int(text)) if whole else float(text)
            except ValueError:
                value = 0.0
            if not 1 <= value < float("inf"):
                problems.append(f"{name}={text!r}: give {'a whole number of bytes' if whole else 'a number'} of at "
                                f"least 1 (the default is {fallback:.0f})")
                return fallback
            return value

        unpacked = read("COSIM_MAX_UNPACKED_BYTES", True, default.unpacked)
        ratio = read("COSIM_MAX_RATIO", False, default.ratio)
        description = read("COSIM_MAX_DESCRIPTION_BYTES", True, default.description)
        if problems:
            raise ConfigError(problems)
        return cls(unpacked=int(unpacked), ratio=ratio, description=int(description))


def _size(n: float) -> str:
    for unit, scale in (("GiB", 1 << 30), ("MiB", _MiB), ("KiB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} bytes"


def _over_total(label: str, member: str, size: str, total: str, limits: Limits) -> ConfigError:
    return ConfigError(f"{label}: {member} unpacks to {size}, which brings the archive to {total}, over the limit "
                       f"of {_size(limits.unpacked)} unpacked; if you trust the archive, set "
                       f"COSIM_MAX_UNPACKED_BYTES to more than {limits.unpacked}")


def _over_ratio(label: str, member: str, size: str, compressed: int, limits: Limits) -> ConfigError:
    return ConfigError(f"{label}: {member} unpacks to {size} from {_size(compressed)}, over the limit of "
                       f"{limits.ratio:g} times its compressed size for a member above {_size(limits.ratio_above)} "
                       f"(a zip bomb?); if you trust the archive, set COSIM_MAX_RATIO to more than {limits.ratio:g}")


def _over_description(label: str, member: str, size: str, limits: Limits) -> ConfigError:
    return ConfigError(f"{label}: {member} unpacks to {size}, over the limit of {_size(limits.description)} for a "
                       "description read into memory; if you trust the archive, set COSIM_MAX_DESCRIPTION_BYTES to "
                       f"more than {limits.description}")


def _damaged(label: str, member: str, exc: BaseException) -> ConfigError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return ConfigError(f"{label}: {member} cannot be unpacked ({text}): the archive is damaged, encrypted or "
                       "compressed in a way Python's zipfile does not read")


def _outside(name: str) -> bool:
    """Whether the member ``name`` would land outside the folder it is unpacked into."""
    posix = PurePosixPath(name)
    if posix.is_absolute() or ".." in posix.parts:
        return True
    return os.name == "nt" and bool(PureWindowsPath(name).drive or PureWindowsPath(name).root)


def check_archive(z: zipfile.ZipFile, label: str, limits: Limits) -> None:
    """ConfigError when the headers of ``z`` already show it past ``limits``, or a member outside the archive's
    folder; ``label`` begins the message (the archive as the user knows it: ``plant.fmu``, ``ssp: track.ssp``)."""
    total = 0
    for info in z.infolist():
        if _outside(info.filename):
            raise ConfigError(f"{label} holds a file outside the archive's folder: {info.filename!r}")
        total += info.file_size
        if info.file_size > limits.ratio_above and info.file_size > limits.ratio * max(info.compress_size, 1):
            ratio = info.file_size / max(info.compress_size, 1)
            raise _over_ratio(label, info.filename, f"{_size(info.file_size)} ({ratio:.0f} times)",
                              info.compress_size, limits)
        if total > limits.unpacked:
            raise _over_total(label, info.filename, _size(info.file_size), _size(total), limits)


class _Count:
    """The bytes unpacked so far, held to the limits as they grow (whatever the headers said)."""

    def __init__(self, label: str, limits: Limits) -> None:
        self.label, self.limits, self.total = label, limits, 0

    def copy(self, info: zipfile.ZipInfo, src: IO[bytes], out: IO[bytes] | None, bound: int | None = None) -> bytes:
        """The member ``info`` from ``src`` into ``out``, or, with ``out`` None, returned (at most ``bound``
        bytes of it)."""
        limits, member, written, parts = self.limits, info.filename, 0, []
        while chunk := src.read(_MiB):
            written += len(chunk)
            if bound is not None and written > bound:
                raise _over_description(self.label, member, f"more than {_size(bound)}", limits)
            if self.total + written > limits.unpacked:
                raise _over_total(self.label, member, f"at least {_size(written)}",
                                  f"at least {_size(self.total + written)}", limits)
            if written > limits.ratio_above and written > limits.ratio * max(info.compress_size, 1):
                raise _over_ratio(self.label, member, f"at least {_size(written)}", info.compress_size, limits)
            if out is None:
                parts.append(chunk)
            else:
                out.write(chunk)
        self.total += written
        return b"".join(parts)


def read_member(z: zipfile.ZipFile, name: str, label: str, limits: Limits) -> bytes:
    """The bytes of the description ``name`` in ``z``, at most ``limits.description`` of them, counted as they
    are read; KeyError when it has no such member, ConfigError past the limits or when it cannot be read."""
    info = z.getinfo(name)
    if info.file_size > limits.description:
        raise _over_description(label, name, _size(info.file_size), limits)
    try:
        with z.open(info) as src:
            return _Count(label, limits).copy(info, src, None, bound=limits.description)
    except _UNREADABLE as exc:
        raise _damaged(label, name, exc) from None


def _open_private(path: Path) -> IO[bytes]:
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    return os.fdopen(os.open(path, flags, 0o600), "wb")


def _mkdir_private(folder: Path) -> None:
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:
        return
    os.chmod(folder, 0o700)  # the umask may have taken more than group and other


def unpack(z: zipfile.ZipFile, into: Path, label: str, limits: Limits) -> None:
    """Every member of ``z`` into the existing folder ``into``, within ``limits`` (checked from the headers,
    then counted while copying), folders 0700 and files 0600; ConfigError saying why not. What was written
    before a refusal stays: the caller removes ``into``."""
    check_archive(z, label, limits)
    count = _Count(label, limits)
    for info in z.infolist():
        parts = PurePosixPath(info.filename).parts
        folder = into
        for part in parts[:-1] if not info.is_dir() else parts:
            folder = folder / part
            _mkdir_private(folder)
        if info.is_dir() or not parts:
            continue
        try:
            with z.open(info) as src, _open_private(folder / parts[-1]) as out:
                count.copy(info, src, out)
        except _UNREADABLE as exc:
            raise _damaged(label, info.filename, exc) from None
        except (IsADirectoryError, NotADirectoryError) as exc:  # "a" a file and "a/b" too
            raise _damaged(label, info.filename, exc) from None


def private_folder_problem(folder: Path, closed: bool = False) -> str | None:
    """Why ``folder`` is not a private folder of this user (None: it is): a symbolic link, not a folder, owned
    by someone else, writable by group or others (or, ``closed``, open to them at all). Looked at with lstat:
    no link is followed."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        return "it does not exist"
    if stat.S_ISLNK(st.st_mode):
        return "it is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a folder"
    if sys.platform != "win32":
        if st.st_uid != os.getuid():
            return f"it belongs to user id {st.st_uid}, not to you ({os.getuid()})"
        if st.st_mode & 0o022:
            return f"others can write into it (mode {stat.S_IMODE(st.st_mode):03o})"
        if closed and st.st_mode & 0o077:
            return f"others can read it (mode {stat.S_IMODE(st.st_mode):03o})"
    return None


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
    cannot work at all (each to be read after the file's name; empty: nothing). Nothing is loaded or run.

    Raises
    ------
    ConfigError
        When its headers show it unpacking past :class:`Limits` (or its description past theirs while read).
    """
    limits = Limits.from_environment()
    try:
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            check_archive(z, path.name, limits)
            try:
                data = read_member(z, "modelDescription.xml", path.name, limits)
            except KeyError:
                return None, names, ["it holds no modelDescription.xml"]
    except (zipfile.BadZipFile, OSError):
        return None, [], ["it is not an FMU (not a zip archive)"]
    try:
        md = read_model_description(data)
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
    """Extract the FMU at ``path`` into a new private directory (0700, files 0600) and instantiate it
    (``ValueError`` saying why not; ConfigError when it unpacks past :class:`Limits`). A directory whose
    instance is not made is removed, whatever ends it."""
    from . import fmi2, fmi3

    limits = Limits.from_environment()
    directory = Path(tempfile.mkdtemp(prefix="cosim-fmu-"))
    try:
        why = private_folder_problem(directory, closed=True)  # mkdtemp's promise, checked
        if why is not None:
            raise ConfigError(f"{path.name}: the folder {directory} made to extract it is not private: {why}; set "
                              "TMPDIR to a folder of your own")
        try:
            with zipfile.ZipFile(path) as z:
                unpack(z, directory, path.name, limits)
        except zipfile.BadZipFile:
            raise ValueError(f"{path.name} is not an FMU (not a zip archive)") from None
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

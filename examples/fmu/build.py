"""Build the example FMUs of this folder from their C sources: ``python examples/fmu/build.py [--out DIR]``.

Each subfolder holding ``<name>.c`` and ``modelDescription.xml`` becomes ``<name>.fmu``, written next to this
file or into ``--out``, with a binary for this platform only. Its modelDescription.xml says how: FMI 2.0
(``fmi2.h``, ``fmi2_model.h`` and ``fmi2_stubs.c`` compiled in, the binary in ``binaries/linux64`` or the
like) or FMI 3.0 (``fmi3.h``, ``fmi3_model.h``, ``fmi3_stubs.c``, the binary in ``binaries/x86_64-linux`` or
the like), one library for each interface it declares (Model Exchange, Co-Simulation), named by its
``modelIdentifier``. Needs a C compiler (``cc``, or the one in ``$CC``).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: what each FMI version compiles in: shared C sources, and the headers packed into the FMU's sources/
SHARED = {
    "2.0": (("fmi2_stubs.c",), ("fmi2_model.h", "fmi2.h")),
    "3.0": (("fmi3_stubs.c",), ("fmi3_model.h", "fmi3.h")),
}


def library_suffix() -> str:
    """The file name ending of a shared library on this platform."""
    system = platform.system()
    return ".dll" if system == "Windows" else ".dylib" if system == "Darwin" else ".so"


def platform_folder(fmi_version: str = "2.0") -> str:
    """The folder under ``binaries/`` of an FMU for this platform: FMI 2.0 names it by system and word size
    (``linux64``, ``darwin64``, ``win64``, ...), FMI 3.0 by a tuple of architecture and system
    (``x86_64-linux``, ``aarch64-darwin``, ``x86_64-windows``, ...)."""
    system = platform.system()
    if fmi_version.startswith("2"):
        bits = "64" if sys.maxsize > 2**32 else "32"
        return {"Windows": "win", "Darwin": "darwin"}.get(system, "linux") + bits
    os_name = {"Windows": "windows", "Darwin": "darwin"}.get(system, "linux")
    machine = platform.machine().lower()
    if machine in ("x86_64", "amd64", "x64"):
        arch = "x86_64" if sys.maxsize > 2**32 else "x86"
    elif machine in ("aarch64", "arm64"):
        arch = "aarch64" if sys.maxsize > 2**32 else "aarch32"
    elif machine in ("i386", "i486", "i586", "i686", "x86"):
        arch = "x86"
    elif machine.startswith("arm"):
        arch = "aarch32"
    else:
        arch = machine
    return f"{arch}-{os_name}"


def compiler() -> str | None:
    """The C compiler to use, or None when there is none."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def interfaces(xml: Path) -> tuple[str, dict[str, str]]:
    """The FMI version of a modelDescription.xml ("2.0" or "3.0") and its interfaces: kind -> modelIdentifier
    (kind ModelExchange or CoSimulation)."""
    root = ET.parse(xml).getroot()
    version = root.get("fmiVersion", "")
    major = "3.0" if version.startswith("3.") else version
    if major not in SHARED:
        raise RuntimeError(f"{xml}: fmiVersion {version!r} is neither 2.0 nor 3.0")
    found = {kind: element.get("modelIdentifier", "") for kind in ("ModelExchange", "CoSimulation")
             if (element := root.find(kind)) is not None}
    if not found:
        raise RuntimeError(f"{xml}: declares neither <ModelExchange> nor <CoSimulation>")
    return major, found


def build(source_dir: Path, out_dir: Path) -> Path:
    """Compile ``source_dir/<name>.c`` and pack it with its modelDescription.xml into ``out_dir/<name>.fmu``
    (``source_dir`` may lie elsewhere: the tests build their own models this way)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found: install one (e.g. apt install gcc) or set $CC")
    name = source_dir.name
    xml = source_dir / "modelDescription.xml"
    version, kinds = interfaces(xml)
    sources, headers = SHARED[version]
    folder, suffix = platform_folder(version), library_suffix()
    identifiers = sorted(set(kinds.values()))
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / f"{name}{suffix}"
        flags = ["-shared", "-fPIC", "-O2", "-Wall", "-Wextra"] + ([] if sys.platform == "darwin" else ["-lm"])
        cmd = [cc, str(source_dir / f"{name}.c"), *(str(HERE / s) for s in sources), f"-I{HERE}", "-o", str(lib),
               *flags]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
        out_dir.mkdir(parents=True, exist_ok=True)
        fmu = out_dir / f"{name}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(xml, "modelDescription.xml")
            for identifier in identifiers:  # one library per interface; the same code when both
                z.write(lib, f"binaries/{folder}/{identifier}{suffix}")
            for source in (source_dir / f"{name}.c", *(HERE / s for s in sources), *(HERE / h for h in headers)):
                z.write(source, f"sources/{source.name}")
    return fmu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE, help="where to write the .fmu files (default: here)")
    args = ap.parse_args()
    for source_dir in sorted(p for p in HERE.iterdir() if (p / "modelDescription.xml").is_file()):
        try:
            print(f"built {build(source_dir, args.out)}")
        except RuntimeError as exc:
            raise SystemExit(f"build.py: {exc}") from None


if __name__ == "__main__":
    main()

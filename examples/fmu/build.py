"""Build the example FMUs of this folder from their C sources: ``python examples/fmu/build.py [--out DIR]``.

Each subfolder holding ``<name>.c`` and ``modelDescription.xml`` becomes ``<name>.fmu`` (FMI 2.0 Model
Exchange, a binary for this platform only), written next to this file or into ``--out``. What all examples
share (``fmi2.h``, ``fmi2_model.h``, ``fmi2_stubs.c``) is compiled in. Needs a C compiler (``cc``, or the
one in ``$CC``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from cosim_bus.fmi import platform_folder

HERE = Path(__file__).resolve().parent


def compiler() -> str | None:
    """The C compiler to use, or None when there is none."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def build(source_dir: Path, out_dir: Path) -> Path:
    """Compile ``source_dir/<name>.c`` and pack it with its modelDescription.xml into ``out_dir/<name>.fmu``
    (``source_dir`` may lie elsewhere: the tests build their own models this way)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found: install one (e.g. apt install gcc) or set $CC")
    name = source_dir.name
    folder, suffix = platform_folder()
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / f"{name}{suffix}"
        flags = ["-shared", "-fPIC", "-O2", "-Wall", "-Wextra"] + ([] if sys.platform == "darwin" else ["-lm"])
        cmd = [cc, str(source_dir / f"{name}.c"), str(HERE / "fmi2_stubs.c"), f"-I{HERE}", "-o", str(lib), *flags]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
        out_dir.mkdir(parents=True, exist_ok=True)
        fmu = out_dir / f"{name}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(source_dir / "modelDescription.xml", "modelDescription.xml")
            z.write(lib, f"binaries/{folder}/{name}{suffix}")
            for source in (source_dir / f"{name}.c", HERE / "fmi2_stubs.c", HERE / "fmi2_model.h", HERE / "fmi2.h"):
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

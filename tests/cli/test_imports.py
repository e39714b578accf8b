"""What a process of ``cosim`` imports, in a fresh interpreter: the help loads the command line's own module and
the standard library; a supplier's service process (``cosim serve``, as ``cosim run`` starts it) loads neither
the system file's models nor plots nor scipy; a run without plots does not load matplotlib."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIG6A = ROOT / "examples" / "paper" / "fig6a.toml"
HEAVY = ("numpy", "pydantic", "msgpack", "zenoh", "matplotlib", "scipy", "fmpy")


def modules_after(code: str) -> set[str]:
    """The modules loaded by ``code`` (which leaves the names in ``loaded``), in a fresh interpreter."""
    script = f"import sys\n{code}\nprint('\\n'.join(sorted(sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return set(proc.stdout.split())


def under(modules: set[str], *packages: str) -> list[str]:
    return sorted(m for m in modules if any(m == p or m.startswith(p + ".") for p in packages))


def test_the_help_imports_only_the_command_line():
    code = ("from cosim_bus.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    loaded = modules_after(code)
    assert under(loaded, *HEAVY) == []
    assert under(loaded, "cosim_bus") == ["cosim_bus", "cosim_bus._version", "cosim_bus.cli", "cosim_bus.errors"]


def test_the_key_expressions_come_without_the_wire_messages():
    # the command line checks run ids and names with them before anything else is needed
    loaded = modules_after("from cosim_bus.protocol import keys")
    assert under(loaded, "pydantic", "msgpack", "cosim_bus.protocol.messages", "cosim_bus.protocol.codec") == []


def test_the_names_imported_on_first_use_are_the_modules_own():
    import cosim_bus
    from cosim_bus import api, protocol, subsystem
    from cosim_bus.protocol import codec, messages

    assert cosim_bus.simulate is api.simulate and cosim_bus.Result is api.Result
    assert cosim_bus.Subsystem is subsystem.Subsystem and cosim_bus.Inputs is subsystem.Inputs
    assert cosim_bus.PROTOCOL_VERSION == messages.PROTOCOL_VERSION
    assert protocol.decode is codec.decode and protocol.StepRequest is messages.StepRequest
    assert set(cosim_bus.__all__) <= set(dir(cosim_bus)) and set(protocol.__all__) <= set(dir(protocol))
    for package in (cosim_bus, protocol):
        with pytest.raises(AttributeError, match="no attribute 'nothing_of_that_name'"):
            package.nothing_of_that_name  # noqa: B018


def test_a_service_process_loads_neither_the_system_models_nor_plots(tmp_path):
    """A real ``cosim run`` over Zenoh, each process told by ``PYTHONPROFILEIMPORTTIME`` to list what it imports
    (the services on their logs); without plots, its own process does not load matplotlib either."""
    env = dict(os.environ, PYTHONPROFILEIMPORTTIME="1")
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(FIG6A), "--out", str(tmp_path / "out"),
                           "--no-plots"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout + proc.stderr

    def imported(text: str) -> set[str]:
        return {line.rsplit("|", 1)[1].strip() for line in text.splitlines() if line.startswith("import time:")}

    coordinator = imported(proc.stderr)
    assert "cosim_bus.config.schema" in coordinator and "zenoh" in coordinator  # the listing is there
    assert under(coordinator, "matplotlib", "cosim_bus.plotting") == []
    for name in ("A", "B"):
        log = (tmp_path / "out" / "logs" / f"{name}.log").read_text(encoding="utf-8")
        service = imported(log)
        assert "cosim_bus.runtime.service" in service and "zenoh" in service, log[-2000:]
        assert under(service, "matplotlib", "scipy", "cosim_bus.config", "cosim_bus.plotting") == []

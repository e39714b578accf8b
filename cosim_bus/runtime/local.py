"""Run a system in this process over the in-memory transport."""

from __future__ import annotations

from pathlib import Path

from ..config import SystemFile
from ..transport.memory import MemoryTransport
from .coordinator import Coordinator, Progress
from .loader import load_class
from .results import RunSummary
from .service import SubsystemService

__all__ = ["memory_coordinator", "run_memory"]


def memory_coordinator(system: SystemFile, run_id: str | None = None) -> Coordinator:
    """A coordinator whose subsystems are services in this process, loaded from each ``source``."""
    services = {
        s.name: SubsystemService(load_class(s.source, system.base_dir, field=f"subsystem.{s.name}.source"),
                                 s.name, workdir=system.base_dir)  # where `cosim run` starts its services
        for s in system.settings.subsystems
    }
    return Coordinator(system.settings, MemoryTransport(services), run_id=run_id, transport_name="memory")


def run_memory(system: SystemFile, out_dir: Path, progress: Progress | None = None) -> RunSummary:
    """Handshake and run; ``ConfigError`` is raised before step 0, run-time failures are in the summary."""
    co = memory_coordinator(system)
    co.handshake()
    return co.run(out_dir, progress)

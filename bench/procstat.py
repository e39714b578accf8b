"""CPU time and memory of this process and its children, read from /proc (Linux), for the benchmarks."""

from __future__ import annotations

import os

TICK = os.sysconf("SC_CLK_TCK")


def children() -> list[int]:
    """PIDs of this process's children (the service processes of an embedded run)."""
    me, out = os.getpid(), []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me:
                out.append(int(entry))
    return out


def cpu(pid: int | str = "self") -> float:
    """User + system CPU seconds of one process."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def cpu_all() -> float:
    """CPU seconds of this process and its live children (nan where /proc cannot be read)."""
    try:
        return cpu() + sum(cpu(p) for p in children())
    except (OSError, ValueError):
        return float("nan")


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0

"""What six large window requests cost a service: time per request and the process's peak memory.

    python bench/window_memory.py

Each request asks subsystem B of the paper (in this process, through the service's own request handler)
for a window of 4,096 samples with a distinct start degree, as a request may; docs/security.md quotes
the output.
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "services"))

from paper_b import SubsystemB  # noqa: E402

from cosim_bus.protocol import DescribeRequest, StepRequest, WindowSpec, decode, encode  # noqa: E402
from cosim_bus.runtime.service import SubsystemService  # noqa: E402


def peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    service = SubsystemService(SubsystemB, "B")
    decode(service.handle(encode(DescribeRequest(run_id="r", subsystem="B"))))
    print(f"| request | start degree | reply | seconds | peak MiB |\n|---|---|---|---:|---:|\n| before | | | | "
          f"{peak_mib():.0f} |")
    for k, degree in enumerate((4095, 4000, 3900, 3800, 3700, 3600)):
        t0 = time.perf_counter()
        spec = WindowSpec(center=[0.0], axes=[[1e-3]], tol=1e-15, max_samples=4096, degree=degree)
        reply = decode(service.handle(encode(StepRequest(run_id="r", step=k, t=0.1 * k, dt=0.1, inputs=[0.0],
                                                          window=spec))))
        print(f"| {k + 1} | {degree} | {reply.kind} | {time.perf_counter() - t0:.3f} | {peak_mib():.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

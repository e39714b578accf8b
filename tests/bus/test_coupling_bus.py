"""The coupling forms over a real Zenoh bus give the memory transport's results.

    coordinator (router) ── tcp/127.0.0.1:PORT ──┬── cosim serve paper_a.py:SubsystemA --name A
                                                  └── cosim serve paper_b.py:SubsystemB --name B

Iterate repeats each step from checkpoints the services keep in their own memory: the repeats, the
polynomial inputs and the passes cross the bus as they do in memory.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from .test_e2e import results, run_case

RK4 = ("--set", "subsystem.A.parameters.integrator=rk4", "--set", "subsystem.B.parameters.integrator=rk4",
       "--set", "subsystem.A.parameters.fct=atan")


# "coupling" (examples/paper/coupling.toml) starts consistently, so iterate starts up over parts of its first
# step; fig6a starts in the reaching phase, where the start-up is given up after its first pass
@pytest.mark.parametrize(("case", "coupling", "zquery"), [("coupling", "iterate", "exact"),
                                                          ("fig6a", "extrapolate", "window"),
                                                          ("fig6a", "iterate", "window")])
def test_zenoh_equals_memory(case, coupling, zquery, tmp_path):
    args = (*RK4, "--set", f"coordinator.coupling={coupling}", "--set", "coordinator.coupling_order=2",
            "--set", f"coordinator.zquery={zquery}", "--set", "run.t_end=3")
    run_case(case, tmp_path / "mem", "--transport", "memory", *args)
    proc = run_case(case, tmp_path / "bus", *args)
    assert f"coupling {coupling} (order 2)" in proc.stdout
    assert " per step (subsystem steps per macro step" in proc.stdout
    _, a = results(tmp_path / "mem")
    _, b = results(tmp_path / "bus")
    assert a.shape == b.shape == (31, 7)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, equal_nan=True)
    mem = json.loads((tmp_path / "mem" / "summary.json").read_text())
    bus = json.loads((tmp_path / "bus" / "summary.json").read_text())
    assert bus["transport"] == "zenoh" and bus["status"] == "completed"
    assert bus["coupling_passes_per_step"] == mem["coupling_passes_per_step"]
    if coupling == "iterate":
        assert bus["coupling_passes_per_step"] > 1.5
        # the first step's start-up passes (over parts of it, from the services' checkpoints) crossed the bus
        assert bus["coupling_startup_passes"] == mem["coupling_startup_passes"]
        assert bus["coupling_startup_passes"] > 2 if case == "coupling" else bus["coupling_startup_passes"] == 1

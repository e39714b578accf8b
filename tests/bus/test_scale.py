"""The generated system of m identical branches on one junction (examples/scale/generate.py): its
compiled structure for several m, and a run over Zenoh (one `cosim serve` process per branch) equal to
the in-memory run. bench/bench_scale.py takes m up to 32.

    src ──▶ node ◀── b1 ... bm     vector: m capacitive branches decide v (z: m currents, m x m Jacobian)
                                   scalar: m inductive branches (z: the node voltage)
"""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.config import load_system
from cosim_bus.runtime.local import memory_coordinator, run_memory
from cosim_bus.runtime.results import read_results

from ..conftest import load_script
from .conftest import ROOT, cosim

generate = load_script(ROOT / "examples" / "scale" / "generate.py", "scale_generate_test")


@pytest.mark.parametrize("m", [2, 5, 16])
def test_vector_form_structure(m, tmp_path):
    path = generate.write(m, tmp_path / "s.toml", "vector")
    plan = memory_coordinator(load_system(path)).handshake()
    assert len(plan.subsystems) == m + 1
    assert plan.boundary == tuple(f"node_b{k + 1}" for k in range(m))
    assert plan.index.tolist() == [2] * (m - 1) + [1]
    assert plan.z0.sum() == pytest.approx(1.0)  # the source's 1 A, shared as C_k


@pytest.mark.parametrize("m", [2, 16])
def test_scalar_form_structure_and_a_consistent_start(m, tmp_path):
    path = generate.write(m, tmp_path / "s.toml", "scalar", t_end=0.2)
    plan = memory_coordinator(load_system(path)).handshake()
    assert plan.boundary == ("node",) and plan.index.tolist() == [2]
    summary = run_memory(load_system(path), tmp_path / "run")
    assert summary.status == "completed" and summary.max_abs_s < 1e-12  # consistent: s = 0 from the start


def test_the_committed_m4_files_are_what_the_generator_writes(tmp_path):
    for name, form in (("m4", "vector"), ("m4_scalar", "scalar")):
        committed = (ROOT / "examples" / "scale" / f"{name}.toml").read_text()
        fresh = generate.write(4, ROOT / "examples" / "scale" / f"{name}.toml.tmp", form)
        try:
            assert fresh.read_text() == committed
        finally:
            fresh.unlink()


def test_m_branches_over_zenoh_equal_memory(tmp_path):
    path = generate.write(6, tmp_path / "m6.toml", "vector", t_end=0.3)
    mem = cosim("run", str(path), "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots")
    bus = cosim("run", str(path), "--out", str(tmp_path / "bus"), "--no-plots")
    assert mem.returncode == 0 and bus.returncode == 0, bus.stdout + bus.stderr
    assert bus.stdout.count("found subsystem") == 7
    _, a = read_results(tmp_path / "mem" / "results.csv")
    _, b = read_results(tmp_path / "bus" / "results.csv")
    np.testing.assert_allclose(np.array(b), np.array(a), rtol=0, atol=1e-9, equal_nan=True)


def test_the_benchmark_measures_a_small_case(tmp_path):
    bench = load_script(ROOT / "bench" / "bench_scale.py", "bench_scale_test")
    row = bench.one(2, "vector", 60, tmp_path)  # enough steps for the services' CPU to show in /proc's ticks
    assert row["subsystems"] == 3 and row["boundary"] == 2 and row["steps"] == 60
    assert 0 < row["between_ms"] < row["zenoh_ms"] * 2 and row["services_cpu_ms"] > 0
    assert 10 < row["service_rss_mb"] < 1000
    assert row["form"] in bench.table([row])

"""Every junction example over a real Zenoh bus (`cosim run`, the embedded default: one `cosim serve`
process per subsystem, ended by PID) gives the results of the in-memory run; `cosim describe` works on
each; a singular ds/dz at the initial point stops `cosim run` before step 0 on the bus too.

    coordinator (router) ── tcp/127.0.0.1:PORT ──┬── cosim serve services/electric.py:... --name src
                                                  ├── ...                                   (one per
                                                  └── cosim serve services/electric.py:... --name L   subsystem)
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cosim_bus.runtime.results import read_results

from .conftest import cosim

EXAMPLES = {
    "electric/scalar": ("run.t_end=0.5", 4),
    "electric/vector": ("run.t_end=0.5", 5),
    "mechanical/holding": ("run.t_end=0.05", 3),
    "refrigeration/branch": ("run.t_end=2.0", 3),
    "refrigeration/branch_reduced": ("run.t_end=2.0", 3),
}


def results(path):
    header, rows = read_results(path / "results.csv")
    return header, np.array(rows)


@pytest.mark.parametrize("example", EXAMPLES, ids=[e.replace("/", "-") for e in EXAMPLES])
def test_zenoh_run_equals_memory_run(example, tmp_path):
    over, n_sub = EXAMPLES[example]
    system = f"examples/{example}.toml"
    mem = cosim("run", system, "--transport", "memory", "--out", str(tmp_path / "mem"), "--no-plots",
                "--set", over)
    assert mem.returncode == 0, mem.stdout + mem.stderr
    bus = cosim("run", system, "--out", str(tmp_path / "bus"), "--no-plots", "--set", over)
    assert bus.returncode == 0, bus.stdout + bus.stderr
    assert "(transport: zenoh, one process per subsystem)" in bus.stdout
    assert bus.stdout.count("found subsystem") == n_sub
    assert "junction " in bus.stdout and "conflict" in bus.stdout
    h1, a = results(tmp_path / "mem")
    h2, b = results(tmp_path / "bus")
    assert h1 == h2 and a.shape == b.shape
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9, equal_nan=True)
    summary = json.loads((tmp_path / "bus" / "summary.json").read_text())
    assert summary["transport"] == "zenoh" and summary["status"] == "completed"
    logs = sorted(p.stem for p in (tmp_path / "bus" / "logs").glob("*.log"))
    assert len(logs) == n_sub


def test_describe_prints_the_compilation(tmp_path):
    got = cosim("describe", "examples/mechanical/holding.toml")
    assert got.returncode == 0, got.stderr
    assert "junction grip (common-flow): vector conflict; A, B, load decide the flow" in got.stdout
    assert "grip_eq_B     index r = 3:  A.x - B.x = 0" in got.stdout
    assert "grip_sum      index r = 1:  grip_A + grip_B + grip_load = 0" in got.stdout
    as_json = cosim("describe", "examples/electric/vector.toml", "--json")
    info = json.loads(as_json.stdout)
    assert [c["index"] for c in info["constraints"]] == [2, 1, 1]
    assert info["links"] == [{"input": "L.v", "from": "C1.v", "junction": "node", "meaning": "the effort of C1"}]
    assert info["initial_jacobian"]["shape"] == [3, 3]


def test_a_singular_start_stops_the_bus_run_before_step_0(tmp_path):
    got = cosim("run", "examples/refrigeration/branch.toml", "--out", str(tmp_path / "bus"), "--no-plots",
                "--set", "junction.merge.bond.B.sign=1")
    assert got.returncode == 2, got.stdout + got.stderr
    assert "singular" in got.stderr and "check the signs of these bonds" in got.stderr
    assert not (tmp_path / "bus" / "results.csv").exists()
    # every service was started and then stopped: each wrote its log and said it stopped
    logs = sorted((tmp_path / "bus" / "logs").glob("*.log"))
    assert [p.stem for p in logs] == ["A", "B", "line"]
    for log in logs:
        assert "stopped" in log.read_text(), log.read_text()

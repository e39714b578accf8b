"""The Python API: ``cosim_bus.simulate`` runs a system file or dict and returns arrays with the summary."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import tomllib

import numpy as np
import pytest

import cosim_bus
from cosim_bus import ConfigError, Result, simulate
from cosim_bus.runtime.results import read_results

from .conftest import PAPER

FIG6A = PAPER / "fig6a.toml"


def fig6a_dict() -> dict:
    """examples/paper/fig6a.toml as a dict, its sources made absolute (a dict's resolve against the cwd)."""
    raw = tomllib.loads(FIG6A.read_text(encoding="utf-8"))
    for s in raw["subsystem"]:
        path, _, cls = s["source"].rpartition(":")
        s["source"] = f"{(PAPER / path).resolve().as_posix()}:{cls}"
    return raw


def test_all_is_pinned():
    assert cosim_bus.__all__ == [
        "PROTOCOL_VERSION",
        "Result",
        "simulate",
        "ConfigError",
        "Description",
        "Input",
        "Inputs",
        "Output",
        "Subsystem",
        "CosimError",
        "DivergenceError",
        "NumericalError",
        "ProtocolError",
        "SingularJacobianError",
        "SubsystemError",
        "SubsystemUnavailable",
        "TransportError",
        "__version__",
    ]
    assert all(hasattr(cosim_bus, name) for name in cosim_bus.__all__)


def test_memory_equals_cosim_run(tmp_path):
    cli = tmp_path / "cli"
    proc = subprocess.run([sys.executable, "-m", "cosim_bus.cli", "run", str(FIG6A), "--transport", "memory",
                           "--out", str(cli), "--no-plots", "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    header, rows = read_results(cli / "results.csv")
    expected = np.array(rows)

    result = simulate(FIG6A)
    assert isinstance(result, Result) and result.out is None
    assert result.status == "completed" and result.converged
    assert result.names == header == ["t", "z.z", "s.g", "g.g", "A.y", "B.y", "remnant"]
    assert len(result) == result.summary.steps + 1 == 101
    for j, name in enumerate(header):
        assert np.array_equal(result[name], expected[:, j], equal_nan=True), name  # bit for bit
    assert result.t is result["t"]
    assert result.z["z"] is result["z.z"] and result.s["g"] is result["s.g"] and result.g["g"] is result["g.g"]
    assert list(result.outputs) == ["A.y", "B.y"]
    assert result.z["z"][-1] == result.summary.final_z["z"]
    with pytest.raises(ValueError):  # read-only
        result.t[0] = 1.0
    with pytest.raises(KeyError, match=r"no column 'C\.y'"):
        result["C.y"]


def test_out_keeps_the_run_and_none_removes_it(tmp_path, monkeypatch):
    kept = simulate(str(FIG6A), out=tmp_path / "run", overrides=("run.t_end=1",))
    assert kept.out == tmp_path / "run"
    assert (kept.out / "results.csv").is_file() and (kept.out / "summary.json").is_file()
    assert len(kept) == 11

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    gone = simulate(FIG6A, overrides="run.t_end=1")  # one override may be a lone string
    assert gone.out is None and list(scratch.iterdir()) == []
    assert np.array_equal(gone["A.y"], kept["A.y"]) and np.isnan(gone["remnant"][0])  # no J at step 0


def test_a_dict_built_system(tmp_path):
    raw = fig6a_dict()
    before = repr(raw)
    result = simulate(raw, overrides=("run.t_end=2",))
    assert repr(raw) == before  # not changed by the overrides
    assert result.status == "completed" and len(result) == 21
    from_file = simulate(FIG6A, overrides=("run.t_end=2",))
    for name in from_file:
        assert np.array_equal(result[name], from_file[name], equal_nan=True), name


def test_a_bad_system_raises_config_error_naming_the_key():
    raw = fig6a_dict()
    raw["coordinator"]["lambda"] = -1.0
    with pytest.raises(ConfigError, match=r"coordinator\.lambda"):
        simulate(raw)
    with pytest.raises(ConfigError, match=r"run\.dt") as info:
        simulate(FIG6A, overrides=["run.dt=-0.1"])
    assert info.value.source == str(FIG6A)
    with pytest.raises(ConfigError, match="transport"):
        simulate(FIG6A, transport="tcp")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="system"):
        simulate(42)  # type: ignore[arg-type]


def test_a_diverging_run_is_returned_with_its_kept_rows(tmp_path):
    result = simulate(FIG6A, out=tmp_path, overrides=("coordinator.lambda=0.02", "run.t_end=30"))
    assert result.status == "diverged" and not result.converged
    assert "raise lambda" in result.summary.message
    failed = result.summary.failed_step
    assert failed is not None and failed < 150
    assert len(result) == failed + 1 == len(read_results(tmp_path / "results.csv")[1])
    assert np.all(np.isfinite(result.z["z"]))


def test_zenoh_equals_memory_with_exact_z_queries(tmp_path):
    pytest.importorskip("zenoh")
    overrides = ("run.t_end=1", "coordinator.zquery=exact")
    memory = simulate(FIG6A, overrides=overrides)
    zenoh = simulate(FIG6A, transport="zenoh", out=tmp_path / "zenoh", overrides=overrides)
    assert zenoh.summary.transport == "zenoh" and memory.summary.transport == "memory"
    assert zenoh.status == memory.status == "completed"
    assert zenoh.names == memory.names and len(zenoh) == len(memory) == 11
    for name in memory:
        np.testing.assert_allclose(zenoh[name], memory[name], rtol=0, atol=1e-12, err_msg=name)
    assert (zenoh.out / "logs" / "A.log").is_file()


def test_importing_the_package_loads_no_numpy_for_the_api():
    """``cosim_bus.simulate`` is there at import, with nothing heavy behind it until it is called."""
    code = ("import sys, cosim_bus; cosim_bus.simulate; "
            "print(','.join(m for m in ('numpy', 'zenoh', 'pydantic', 'msgpack') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "", proc.stdout + proc.stderr

"""The paper's example over a real Zenoh bus: `cosim run` (embedded) and separate `cosim` commands.

    coordinator (router) ── tcp/127.0.0.1:PORT ──┬── cosim serve paper_a.py:SubsystemA --name A
                                                  └── cosim serve paper_b.py:SubsystemB --name B
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time

import numpy as np
import pytest

from cosim_bus import PROTOCOL_VERSION
from cosim_bus.runtime.results import read_results

from .conftest import COSIM, ROOT, Processes, cosim, free_port

A = "services/paper_a.py:SubsystemA"
B = "services/paper_b.py:SubsystemB"


def results(path):
    header, rows = read_results(path / "results.csv")
    return header, np.array(rows)


def run_case(case, out, *extra):
    proc = cosim("run", f"examples/paper/{case}.toml", "--out", str(out), "--no-plots", *extra)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


@pytest.mark.parametrize("case", ["fig6a", "fig9b"])
def test_zenoh_exact_equals_memory(case, tmp_path):
    run_case(case, tmp_path / "mem", "--transport", "memory", "--set", "coordinator.zquery=exact")
    proc = run_case(case, tmp_path / "bus", "--set", "coordinator.zquery=exact")
    assert "(transport: zenoh, one process per subsystem)" in proc.stdout
    assert "found subsystem A" in proc.stdout and "found subsystem B" in proc.stdout
    h1, a = results(tmp_path / "mem")
    h2, b = results(tmp_path / "bus")
    assert h1 == h2 and a.shape == b.shape == (101, 7)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, equal_nan=True)
    summary = json.loads((tmp_path / "bus" / "summary.json").read_text())
    assert summary["transport"] == "zenoh" and summary["status"] == "completed"
    n = summary["config"]["coordinator"]["n"]
    # exact form: the step carries the first z-query, then at most one round trip per fast iteration
    assert 2 + 100 * 2 <= summary["round_trips"] <= 2 + 100 * (n + 1)
    assert summary["round_trips"] == json.loads((tmp_path / "mem" / "summary.json").read_text())["round_trips"]


def test_zenoh_window_agrees_with_exact(tmp_path):
    run_case("fig6c", tmp_path / "exact", "--transport", "memory", "--set", "coordinator.zquery=exact")
    proc = run_case("fig6c", tmp_path / "window")
    assert "z-query window" in proc.stdout
    _, a = results(tmp_path / "exact")
    _, b = results(tmp_path / "window")
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-6, equal_nan=True)
    summary = json.loads((tmp_path / "window" / "summary.json").read_text())
    exact = json.loads((tmp_path / "exact" / "summary.json").read_text())
    # one round trip per step (plus handshake and fallbacks) instead of one per fast iteration
    assert summary["round_trips"] == 2 + 100 + summary["window_fallbacks"]
    assert summary["window_fallbacks"] < 50 and summary["round_trips"] < exact["round_trips"] / 2


def test_separate_commands(procs: Processes, router, tmp_path):
    procs.start(["serve", A, "--name", "A", "--run", "sep", "--connect", router], "A")
    procs.start(["serve", B, "--name", "B", "--run", "sep", "--connect", router], "B")
    out = tmp_path / "out"
    proc = cosim("coordinate", "examples/paper/fig9b.toml", "--connect", router, "--run", "sep",
                 "--out", str(out), "--no-plots", "--set", "coordinator.zquery=exact", "--stop-services")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "found subsystem A" in proc.stdout
    run_case("fig9b", tmp_path / "mem", "--transport", "memory", "--set", "coordinator.zquery=exact")
    np.testing.assert_allclose(results(out)[1], results(tmp_path / "mem")[1], rtol=0, atol=1e-12,
                               equal_nan=True)
    for p in procs.procs[1:]:  # told to stop at the end of the run
        assert p.wait(10) == 0
    assert "A stopped after" in procs.log("A")


def test_missing_subsystem_is_named(procs: Processes, router, tmp_path):
    procs.start(["serve", A, "--name", "A", "--run", "miss", "--connect", router], "A")
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "miss",
                 "--out", str(tmp_path / "out"), "--wait", "3")
    assert proc.returncode == 1
    assert "subsystem B not found on run 'miss' after 3 s (found: A)" in proc.stderr
    assert "Nothing was reachable" not in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()  # stopped before step 0
    # the hint is a command that works from here as given (the system file's path, relative to the file,
    # is turned into one relative to the current directory)
    hint = proc.stderr.split("Start it with: ", 1)[1].strip()
    assert hint == f"cosim serve services/paper_b.py:SubsystemB --name B --run miss --connect {router}"
    procs.start(shlex.split(hint)[1:], "B")
    again = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "miss",
                  "--out", str(tmp_path / "out"), "--wait", "15", "--no-plots")
    assert again.returncode == 0, again.stdout + again.stderr


def test_nothing_reachable_is_told(tmp_path):
    """A coordinator told to connect where no router listens says so while it waits, and in its error."""
    port = free_port()
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", f"tcp/127.0.0.1:{port}", "--run",
                 "alone", "--out", str(tmp_path / "out"), "--wait", "3")
    assert proc.returncode == 1
    assert f"waiting for A, B on run alone ... (nothing reachable at tcp/127.0.0.1:{port} yet)" in proc.stdout
    assert (f"Nothing was reachable at tcp/127.0.0.1:{port}: start a router there first "
            f"(cosim router --listen tcp/127.0.0.1:{port}), or check the address.") in proc.stderr


def test_port_mismatch_stops_before_step_0(procs: Processes, router, tmp_path):
    procs.start(["serve", A, "--name", "A", "--run", "pm", "--connect", router], "A")
    procs.start(["serve", "services/lti.py:LTI", "--name", "B", "--run", "pm", "--connect", router], "B")
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "pm",
                 "--out", str(tmp_path / "out"), "--wait", "10")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "subsystem.B.parameters: LTI: x0 must hold 1 values, got 3" in proc.stderr
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "pm",
                 "--out", str(tmp_path / "out"), "--wait", "10", "--set", "subsystem.B.parameters.x0=[0.0]")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "subsystem.B.inputs.u: B has no input 'u' (inputs: u1)" in proc.stderr
    assert "constraint.g.outputs: subsystem B has no output 'y' (outputs: y1)" in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


def test_protocol_mismatch_is_named(procs: Processes, router, tmp_path):
    procs.start(["serve", A, "--name", "A", "--run", "pv", "--connect", router], "A")
    old = subprocess.Popen([sys.executable, str(ROOT / "tests" / "bus" / "old_protocol.py"), B, "B", "pv",
                            router], cwd=ROOT)
    procs.procs.append(old)
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "pv",
                 "--out", str(tmp_path / "out"), "--wait", "10")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"subsystem.B: speaks protocol 99, the coordinator {PROTOCOL_VERSION}" in proc.stderr


def test_service_survives_malformed_messages(procs: Processes, router):
    import zenoh

    from cosim_bus.protocol import DescribeReply, DescribeRequest, ErrorReply, decode, encode, keys
    from cosim_bus.transport.zenoh_bus import BusOptions, ZenohTransport, open_session, wait_for_subsystems

    procs.start(["serve", A, "--name", "A", "--run", "mal", "--connect", router], "A")
    with open_session(BusOptions(mode="client", connect=(router,))) as s:
        assert wait_for_subsystems(s, "mal", ["A"], 20) == {"A"}
        garbage = [b"", b"\xff\x00garbage", encode(DescribeRequest(run_id="mal", subsystem="A"))[:-3],
                   b"\x81\xa4kind\xa4step"]
        for phase in ("describe", "step", "top"):
            for payload in garbage:
                replies = list(s.get(keys.sub_key("mal", "A", phase), payload=payload, timeout=5.0,
                                     consolidation=zenoh.ConsolidationMode.NONE))
                assert len(replies) == 1 and replies[0].ok is not None
                err = decode(replies[0].ok.payload.to_bytes())
                assert isinstance(err, ErrorReply) and err.code in ("malformed", "schema")
        transport = ZenohTransport(s, "mal", ["A"], timeout=5.0)
        reply = decode(transport.exchange("describe", {"A": encode(DescribeRequest(run_id="mal",
                                                                                     subsystem="A"))})["A"])
        assert isinstance(reply, DescribeReply) and reply.outputs[0].order == 2
        transport.close()


def test_watch_prints_live_status(procs: Processes, router, tmp_path):
    procs.start(["serve", A, "--name", "A", "--run", "w1", "--connect", router], "A")
    procs.start(["serve", B, "--name", "B", "--run", "w1", "--connect", router], "B")
    watch = subprocess.Popen(COSIM + ["watch", "w1", "--connect", router, "--timeout", "60"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    procs.procs.append(watch)
    assert watch.stdout is not None
    assert "waiting for status" in watch.stdout.readline()
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--connect", router, "--run", "w1",
                 "--out", str(tmp_path / "out"), "--no-plots", "--set", "run.t_end=50")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out, _ = watch.communicate(timeout=30)
    assert out.count("[running] step 0/500") == 1, out  # once, though step 0's row follows the status
    assert "[completed] step 500/500: completed 500 steps" in out
    assert watch.returncode == 0  # it saw the run end (one it never sees ends with 1: tests/bus/test_hints.py)


def test_watch_says_when_nothing_is_reachable_and_when_it_is(procs: Processes):
    port = free_port()
    locator = f"tcp/127.0.0.1:{port}"
    watch = subprocess.Popen(COSIM + ["watch", "w2", "--connect", locator, "--timeout", "60"], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    procs.procs.append(watch)
    assert watch.stdout is not None
    assert "waiting for status" in watch.stdout.readline()
    assert watch.stdout.readline().strip() == (f"cosim watch: nothing reachable at {locator} yet; is a router "
                                               f"running there (cosim router --listen {locator})?")
    procs.start(["router", "--listen", locator], "router")
    assert watch.stdout.readline().strip() == f"cosim watch: connected to {locator}"
    watch.terminate()  # it would wait for a run's status until its timeout
    watch.communicate(timeout=10)


def test_one_process_serves_several_subsystems(tmp_path):
    """`cosim run --group-by-source`: the four identical branches share one `cosim serve --name ... x4`."""
    mem = cosim("run", "examples/scale/m4.toml", "--transport", "memory", "--out", str(tmp_path / "mem"),
                "--no-plots", "--set", "run.t_end=0.5")
    assert mem.returncode == 0, mem.stdout + mem.stderr
    proc = cosim("run", "examples/scale/m4.toml", "--out", str(tmp_path / "bus"), "--no-plots", "--group-by-source",
                 "--set", "run.t_end=0.5")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    started = next(line for line in proc.stdout.splitlines() if "started" in line)
    assert started.count("(pid") == 2  # the branches' process and the source's
    logs = sorted(p.name for p in (tmp_path / "bus" / "logs").iterdir())
    assert len(logs) == 2
    np.testing.assert_allclose(results(tmp_path / "bus")[1], results(tmp_path / "mem")[1], rtol=0, atol=1e-6,
                               equal_nan=True)
    # the branches' step requests went in one query: 2 queries a step (source, branches), not 5
    summary = json.loads((tmp_path / "bus" / "summary.json").read_text())
    assert summary["batches"] == {"b1": ["b1", "b2", "b3", "b4"]}
    assert 2.0 <= summary["queries_per_step"] < 2.2 and summary["round_trips_per_step"] < 1.1
    assert "the requests to b1, b2, b3, b4 go in one query per process" in proc.stdout


def test_a_process_serving_several_subsystems_takes_batches_and_refuses_bad_ones(procs: Processes, router):
    import zenoh

    from cosim_bus.protocol import (
        BatchRequest,
        DescribeReply,
        DescribeRequest,
        ErrorReply,
        StepReply,
        StepRequest,
        decode,
        encode,
        keys,
    )
    from cosim_bus.transport.zenoh_bus import BusOptions, ZenohTransport, open_session, wait_for_subsystems

    procs.start(["serve", "services/lti.py:LTI", "--name", "p", "--name", "q", "--run", "bt", "--connect", router],
                "pq")
    with open_session(BusOptions(mode="client", connect=(router,))) as s:
        assert wait_for_subsystems(s, "bt", ["p", "q"], 20) == {"p", "q"}
        transport = ZenohTransport(s, "bt", ["p", "q"], timeout=5.0)
        described = {n: decode(transport.exchange("describe", {n: encode(DescribeRequest(run_id="bt",
                                                                                          subsystem=n))})[n])
                     for n in ("p", "q")}
        assert all(isinstance(d, DescribeReply) and d.batch == "p" for d in described.values())
        key = keys.sub_batch("bt", "p")
        for payload in (b"\xff\x00garbage", encode(BatchRequest(run_id="bt", phase="step", requests={"z": b""})),
                        encode(StepRequest(run_id="bt", step=0, t=0.0, dt=0.1, inputs=[0.0]))):
            replies = list(s.get(key, payload=payload, timeout=5.0, consolidation=zenoh.ConsolidationMode.NONE))
            assert len(replies) == 1 and replies[0].ok is not None
            err = decode(replies[0].ok.payload.to_bytes())
            assert isinstance(err, ErrorReply) and err.code in ("malformed", "wrong_subsystem", "wrong_kind"), err
        # every step reply is also published on the subsystem's output key, batched or not
        published: list[tuple[str, bytes]] = []
        outputs = s.declare_subscriber(keys.run_prefix("bt") + "/sub/*/out", lambda sample: published.append(
            (str(sample.key_expr), sample.payload.to_bytes())))
        # still serving: one query steps both, exactly as two single queries would
        transport.use_batches({"p": "p", "q": "p"})
        step = {n: encode(StepRequest(run_id="bt", step=0, t=0.0, dt=0.1, inputs=[1.0])) for n in ("p", "q")}
        before = transport.queries
        got = transport.exchange("step", step)
        assert transport.queries - before == 1
        assert all(isinstance(decode(got[n]), StepReply) and decode(got[n]).step == 0 for n in ("p", "q"))
        again = transport.exchange("step", {"q": step["q"]})  # one subsystem alone: its own key, from cache
        assert again["q"] == got["q"]
        deadline = time.monotonic() + 5
        while len(published) < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        outputs.undeclare()
        assert sorted(published) == sorted([(keys.sub_out("bt", "p"), got["p"]), (keys.sub_out("bt", "q"), got["q"]),
                                            (keys.sub_out("bt", "q"), got["q"])])
        transport.close()

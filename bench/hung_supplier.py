"""A hung supplier, many times over: SIGSTOP of subsystem A (it keeps checkpoints) at a random step, under
`cosim run` and under `cosim coordinate` with services on a router of this script's own (loopback).

    python bench/hung_supplier.py [--times 20] [--write]

Under `cosim run` the documented outcome is: A ended by its PID, a replacement restored, the run completed
with the results of an uninterrupted run (compared to the byte with a memory run). Under `cosim coordinate`
(nobody to restart A) with --resume-wait 3: the run fails naming A within the 2 s reply timeout plus the
3 s of --resume-wait. The table counts each outcome and the time from the SIGSTOP to the exit.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import results_file  # noqa: E402

COSIM = [sys.executable, "-m", "cosim_bus.cli"]
SYSTEM = "examples/paper/fig6a.toml"
A = f"{ROOT / 'tests' / 'bus' / 'slow.py'}:CheckpointedSlowA"
B = "services/paper_b.py:SubsystemB"
SETTINGS = ["--set", "run.t_end=12", "--set", "subsystem.A.parameters.delay=0.01", "--set", "coordinator.zquery=exact",
            "--no-plots"]


def rows(path: Path) -> int:
    try:
        return path.read_text().count("\n") - 1
    except FileNotFoundError:
        return 0


def wait_rows(path: Path, n: int, proc: subprocess.Popen[Any]) -> None:
    deadline = time.monotonic() + 60
    while rows(path) < n:
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError("the run ended or stalled before the fault")
        time.sleep(0.02)


def under_run(out: Path, at: int, reference: bytes) -> dict[str, Any]:
    proc = subprocess.Popen(COSIM + ["run", SYSTEM, "--out", str(out), *SETTINGS, "--set", f"subsystem.A.source={A}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)
    assert proc.stdout is not None
    line = ""
    while "started A (pid" not in line:
        line = proc.stdout.readline()
    pid = int(line.split("started A (pid ")[1].split(")")[0])
    wait_rows(out / "results.csv", at, proc)
    t0 = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    proc.communicate(timeout=120)
    took = time.monotonic() - t0
    left = Path(f"/proc/{pid}").exists() and open(f"/proc/{pid}/stat").read().split(")")[-1].split()[0] != "Z"
    if left:
        os.kill(pid, signal.SIGKILL)
    same = (out / "results.csv").read_bytes() == reference
    outcome = "replaced, identical" if proc.returncode == 0 and same else f"exit {proc.returncode}, same={same}"
    return {"outcome": outcome + (", hung process left" if left else ""), "seconds": took}


def under_coordinate(router: str, out: Path, at: int, run: str, state: Path) -> dict[str, Any]:
    a = subprocess.Popen(COSIM + ["serve", A, "--name", "A", "--run", run, "--mode", "client", "--connect", router,
                                  "--state-dir", str(state)], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    b = subprocess.Popen(COSIM + ["serve", B, "--name", "B", "--run", run, "--mode", "client", "--connect", router],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    co = subprocess.Popen(COSIM + ["coordinate", SYSTEM, "--run", run, "--mode", "client", "--connect", router,
                                   "--out", str(out), "--stop-services", "--resume-wait", "3", *SETTINGS],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_rows(out / "results.csv", at, co)
        t0 = time.monotonic()
        os.kill(a.pid, signal.SIGSTOP)
        co.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        for p in (a, b, co):
            if p.poll() is None:
                p.kill()
                p.wait()
    summary = json.loads((out / "summary.json").read_text())
    ok = co.returncode == 1 and summary["subsystem"] == "A" and took < 2 + 3 + 4
    return {"outcome": "failed naming A in time" if ok else f"exit {co.returncode}: {summary['message'][:80]}",
            "seconds": took}


def measure(times: int) -> dict[str, Any]:
    rng = random.Random(2026)
    res: dict[str, list[dict[str, Any]]] = {"cosim run": [], "cosim coordinate": []}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        mem = subprocess.run(COSIM + ["run", SYSTEM, "--transport", "memory", "--out", str(work / "mem"), *SETTINGS,
                                      "--set", f"subsystem.A.source={A}"], cwd=ROOT, capture_output=True)
        assert mem.returncode == 0, mem.stderr
        reference = (work / "mem" / "results.csv").read_bytes()
        for i in range(times):
            res["cosim run"].append(under_run(work / f"run{i}", rng.randrange(10, 100), reference))
            print(f"  cosim run {i}: {res['cosim run'][-1]}", file=sys.stderr)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        router = f"tcp/127.0.0.1:{port}"
        r = subprocess.Popen(COSIM + ["router", "--listen", router], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        try:
            time.sleep(1.0)
            for i in range(times):
                res["cosim coordinate"].append(under_coordinate(router, work / f"co{i}", rng.randrange(10, 100),
                                                                f"hung{i}", work / "state"))
                print(f"  cosim coordinate {i}: {res['cosim coordinate'][-1]}", file=sys.stderr)
        finally:
            r.terminate()
            r.wait()
    return {"times": times, "runs": res}


def markdown(res: dict[str, Any]) -> str:
    lines = [f"```\n$ python bench/hung_supplier.py --times {res['times']}\n```", "",
             "| under | outcome | runs | seconds from SIGSTOP to exit (min .. max) |", "|---|---|---:|---|"]
    for under, runs in res["runs"].items():
        for outcome in sorted({r["outcome"] for r in runs}):
            got = [r["seconds"] for r in runs if r["outcome"] == outcome]
            lines.append(f"| `{under}` | {outcome} | {len(got)} | {min(got):.1f} .. {max(got):.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--times", type=int, default=20)
    parser.add_argument("--write", action="store_true", help="write bench/README.md and bench/hung_supplier.json")
    args = parser.parse_args(argv)
    res = measure(args.times)
    table = markdown(res)
    print(table)
    if args.write:
        results_file.write("hung_supplier", "hung-supplier", "A hung supplier, twenty times", res, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``cosim run`` over Zenoh keeps its services' checkpoints in ``OUT/state`` while the run goes (a restarted
service resumes from them: tests/bus/test_resume.py) and removes them when it ends, when nothing can resume
the run any more: runs into the same folder do not pile them up, and an earlier run's leftovers go too."""

from __future__ import annotations

import json
import subprocess
import time

from .conftest import COSIM, ROOT, cosim
from .test_faults import SYSTEM

CKPT_A = ROOT / "tests" / "bus" / "slow.py"


def checkpoints(out) -> list[str]:
    state = out / "state"
    return sorted(p.name for p in state.iterdir()) if state.is_dir() else []


def run_fig6a(out) -> None:
    done = cosim("run", SYSTEM, "--no-plots", "--out", str(out))
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"


def test_a_completed_run_leaves_no_checkpoints_and_runs_do_not_pile_them_up(tmp_path):
    out = tmp_path / "out"
    run_fig6a(out)
    assert not (out / "state").exists()
    # what an earlier version left there (it kept the last 3 states of each subsystem, 6 files a run)
    (out / "state").mkdir()
    leftovers = ["A.0123456789ab.98.ckpt", "A.0123456789ab.99.ckpt", "B.0123456789ab.100.tmp"]
    for name in leftovers:
        (out / "state" / name).write_bytes(b"\x80")
    run_fig6a(out)
    assert checkpoints(out) == [] and not (out / "state").exists()


def test_the_checkpoints_are_there_while_the_run_goes(tmp_path):
    # A checkpointed and slowed to 10 ms a step (300 steps): its checkpoints appear while the run goes, the
    # last three states at most, and are gone once it has ended
    out = tmp_path / "out"
    proc = subprocess.Popen(COSIM + ["run", SYSTEM, "--no-plots", "--out", str(out), "--set", "run.t_end=30",
                                     "--set", f"subsystem.A.source={CKPT_A}:CheckpointedSlowA",
                                     "--set", "subsystem.A.parameters.delay=0.01"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen: set[str] = set()
    most = 0
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            now = [n for n in checkpoints(out) if n.startswith("A.") and n.endswith(".ckpt")]
            seen.update(now)
            most = max(most, len(now))
            time.sleep(0.02)
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, output
    # the last three states (a fourth for the moment between writing the newest and removing the oldest)
    assert len(seen) > 4 and 1 <= most <= 4, (sorted(seen), most)
    assert checkpoints(out) == []

"""What the coordinator publishes for ``cosim watch`` (RunMonitor), recorded from a session that keeps every
put: each status once, the running step only when it moved on, and every row, as RunStatus and RunRows
messages (schemas/run_status.schema.json, run_rows.schema.json)."""

from __future__ import annotations

from cosim_bus.protocol import RunRows, RunStatus, decode
from cosim_bus.runtime.local import memory_coordinator
from cosim_bus.transport.zenoh_bus import RunMonitor

from ..conftest import paper_system


class _Publisher:
    def __init__(self, key: str, puts: list[tuple[str, object]]) -> None:
        self.key, self.puts = key, puts

    def put(self, payload: bytes) -> None:
        message = decode(payload)
        assert isinstance(message, RunStatus | RunRows)
        self.puts.append((self.key, message.model_dump()))

    def undeclare(self) -> None:
        pass


class _Session:
    """Enough of a zenoh.Session for RunMonitor: its publishers record what they put."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, object]] = []

    def declare_publisher(self, key: str, **_: object) -> _Publisher:
        return _Publisher(key, self.puts)

    def liveliness(self) -> _Session:
        return self

    def declare_token(self, key: str) -> _Publisher:
        return _Publisher(key, self.puts)


def test_each_status_is_published_once(tmp_path):
    session = _Session()
    co = memory_coordinator(paper_system("fig6a", "run.t_end=1"))
    co.handshake()
    monitor = RunMonitor(session, co.run_id, co.plan.columns(), period=0.0)  # a status with every row
    summary = co.run(tmp_path, None, monitor)
    monitor.close()
    status = [(info["status"], info["step"]) for key, info in session.puts if key.endswith("/status")]
    assert status == [("running", k) for k in range(11)] + [("completed", 10)]  # step 0 once
    rows = [r for key, batch in session.puts if key.endswith("/row") for r in batch["rows"]]
    assert len(rows) == 11  # step 0's row and one per step
    final = next(info for key, info in reversed(session.puts) if key.endswith("/status"))
    assert final["final_z"] == summary.final_z and final["late_max_abs_g"] == summary.late_max_abs_g

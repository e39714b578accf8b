"""Retried requests never step twice; a reply for another step or run is discarded with a warning."""

from __future__ import annotations

import logging

import numpy as np

from cosim_bus.protocol import StepReply, decode, encode
from cosim_bus.runtime.coordinator import Coordinator
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results
from cosim_bus.runtime.service import SubsystemService
from cosim_bus.transport.memory import MemoryTransport

from ..conftest import paper_system


class Replaying(MemoryTransport):
    """Answers the step request of step ``at`` for A first with A's reply to the previous step, and once
    with a reply of another run; the coordinator must discard both and ask again."""

    def __init__(self, services, at: int) -> None:
        super().__init__(services)
        self.at = at
        self.previous: bytes | None = None
        self.tricks = ["stale step", "other run"]

    def exchange(self, phase, requests):
        replies = super().exchange(phase, requests)
        if phase == "step" and "A" in replies:
            msg = decode(replies["A"])
            if isinstance(msg, StepReply) and msg.step == self.at and self.tricks:
                trick = self.tricks.pop(0)
                fake = self.previous if trick == "stale step" else encode(msg.model_copy(update={"run_id": "other"}))
                self.previous = replies["A"]
                return {**replies, "A": fake}
            self.previous = replies["A"]
        return replies


def test_stale_and_foreign_replies_are_discarded(tmp_path, caplog):
    system = paper_system("fig6a", "coordinator.zquery=exact")
    services = {s.name: SubsystemService(load_class(s.source, system.base_dir), s.name)
                for s in system.config.subsystems}
    co = Coordinator(system.settings, Replaying(services, at=7))
    co.handshake()
    with caplog.at_level(logging.WARNING, logger="cosim_bus.runtime.coordinator"):
        summary = co.run(tmp_path / "tricked")
    assert summary.status == "completed"
    assert "discarded a step reply of subsystem A for run" in caplog.text and "step 6" in caplog.text
    assert "for run 'other' step 7" in caplog.text
    # A stepped exactly once per step: the re-sent requests were answered from its cache
    reference = run_memory(paper_system("fig6a", "coordinator.zquery=exact"), tmp_path / "plain")
    assert reference.status == "completed"
    a = np.array(read_results(tmp_path / "tricked" / "results.csv")[1])
    b = np.array(read_results(tmp_path / "plain" / "results.csv")[1])
    np.testing.assert_array_equal(a[:, :-1], b[:, :-1])
    assert summary.round_trips == reference.round_trips + 2  # the two re-sent step requests

"""The per-step path of the coordinator: where window fits start, and rows kept when sending fails."""

from __future__ import annotations

import numpy as np
import pytest

from cosim_bus.errors import TransportError
from cosim_bus.numerics import chebyshev
from cosim_bus.protocol import StepReply, StepRequest, TopReply, TopRequest, decode
from cosim_bus.runtime.local import memory_coordinator
from cosim_bus.runtime.results import read_results
from cosim_bus.transport.memory import MemoryTransport

from ..conftest import paper_system


class Recording(MemoryTransport):
    """Keeps, per subsystem and in order, the degree each window request starts at and each fit it got."""

    def __init__(self, services) -> None:
        super().__init__(services)
        self.events: dict[str, list[tuple[str, object]]] = {}

    def exchange(self, phase, requests):
        replies = super().exchange(phase, requests)
        for name, data in requests.items():
            req, rep = decode(data), decode(replies[name])
            if isinstance(req, StepRequest | TopRequest) and req.window is not None:
                log = self.events.setdefault(name, [])
                log.append(("asked", req.window.degree))
                if isinstance(rep, StepReply | TopReply) and rep.window is not None:
                    log.append(("fit", rep.window))
        return replies


def test_each_window_fit_starts_at_the_degree_the_last_one_needed(tmp_path):
    co = memory_coordinator(paper_system("fig6c", "run.t_end=100"))
    co.transport = Recording(co.transport.services)
    co.handshake()
    assert co.run(tmp_path).status == "completed"
    tol = co.config.coordinator.window_tol
    asked_above_start = 0
    for name, log in co.transport.events.items():
        expected = chebyshev.START_DEGREE
        for what, value in log:
            if what == "asked":
                assert value == expected, name
                asked_above_start += value > chebyshev.START_DEGREE
            elif value.converged:  # a fit that did not converge leaves the start where it was
                coeffs = np.asarray(value.coefficients).reshape(1, value.degree + 1)
                expected = chebyshev.next_start_degree(coeffs, tol)
    assert asked_above_start > 0  # fig6c needs degrees above 4 at times: the hint is exercised


class FailingSend(MemoryTransport):
    """Refuses to send the step request of step ``at``."""

    def __init__(self, services, at: int) -> None:
        super().__init__(services)
        self.at, self.sent = at, 0

    def send(self, phase, requests):
        if phase == "step":
            if self.sent == self.at:
                raise TransportError("the link went down")
            self.sent += 1
        return super().send(phase, requests)


@pytest.mark.parametrize("zquery", ["window", "exact"])
def test_the_row_of_a_step_is_kept_when_sending_the_next_one_fails(zquery, tmp_path):
    co = memory_coordinator(paper_system("fig6a", f"coordinator.zquery={zquery}"))
    co.transport = FailingSend(co.transport.services, at=5)
    co.handshake()
    summary = co.run(tmp_path)
    assert summary.status == "failed" and summary.failed_step == 5 and summary.steps == 5
    assert "failed at step 5" in summary.message and "the link went down" in summary.message
    _, rows = read_results(tmp_path / "results.csv")
    assert [round(r[0], 9) for r in rows] == [round(0.1 * k, 9) for k in range(6)]  # t = 0 and steps 1..5

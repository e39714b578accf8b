"""What the coordinator receives is validated too: a subsystem's reply with fields replaced by wrong types,
wrong sizes, NaN or another run's values stops the handshake (a ConfigError naming the subsystem) or ends
the run with status failed or diverged and a message, never with another exception. (A value of the right
type and size, a plausible lie, cannot be told from the truth: that is what the supplier is trusted with.)

    coordinator ── memory transport ── (one reply of the run mutated) ── services A, B of the paper
"""

from __future__ import annotations

import math

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim_bus.errors import ConfigError, CosimError
from cosim_bus.runtime.local import memory_coordinator

from ..conftest import paper_system

VALUES = st.sampled_from([
    None, 0, -1, 1, 2**40, 0.5, math.nan, math.inf, "x", "other-run", [], [0.5], [[0.5]], [[0.5, 1.0]], [[]],
    [[math.nan]], [[math.inf, 0.0]], {}, {"a": 1}, True, [[0.5]] * 3, [[[0.5]]], [[[0.5, 1.0]]],
    {"degree": 2, "coefficients": [0.0], "error": [0.0], "converged": True, "samples": 3},
])


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(exact=st.booleans(), which=st.integers(0, 8), who=st.sampled_from(["A", "B"]),
       changes=st.lists(st.tuples(st.integers(0, 12), VALUES), min_size=1, max_size=2))
def test_a_bad_reply_stops_the_run_with_a_cosim_error(tmp_path_factory, exact, which, who, changes):
    overrides = ["run.t_end=0.5"] + (["coordinator.zquery=exact"] if exact else [])
    co = memory_coordinator(paper_system("fig6a", *overrides))
    exchange = co.transport.exchange
    seen = [0]
    mutated: list[dict] = []

    def tampered(phase, requests):
        replies = exchange(phase, requests)
        seen[0] += 1
        if seen[0] - 1 == which and who in replies:
            obj = msgpack.unpackb(replies[who])
            names = [*sorted(obj), "extra"]
            for index, value in changes:
                obj[names[index % len(names)]] = value
            mutated.append(obj)
            replies[who] = msgpack.packb(obj, use_bin_type=True)
        return replies

    co.transport.exchange = tampered
    try:
        co.handshake()
        summary = co.run(tmp_path_factory.mktemp("run"))
    except ConfigError as exc:  # a bad description: refused before step 0, naming the subsystem
        assert any(f"subsystem.{who}" in p for p in exc.problems), exc.problems
        return
    except CosimError:
        return
    assert summary.status in ("completed", "failed", "diverged") and summary.message

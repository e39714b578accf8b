"""A service's checkpoints on its own disk are protocol messages (``Checkpoint``, schemas/checkpoint.schema.json);
a checkpoint written as a plain map by an earlier version still restores."""

from __future__ import annotations

import msgpack

from cosim_bus.protocol import Checkpoint, DescribeRequest, RestoreReply, RestoreRequest, StepRequest, decode, encode
from cosim_bus.runtime.service import SubsystemService

from ..conftest import load_script
from ..fmi.test_fmi import ROOT

SubsystemA = load_script(ROOT / "services" / "paper_a.py", "checkpoint_paper_a").SubsystemA
RUN = "ckpt"


def test_checkpoints_are_messages_and_old_ones_still_restore(tmp_path):
    service = SubsystemService(SubsystemA, "A", tmp_path, run_id=RUN)
    decode(service.handle(encode(DescribeRequest(run_id=RUN, subsystem="A"))))
    for k in range(2):
        decode(service.handle(encode(StepRequest(run_id=RUN, step=k, t=0.1 * k, dt=0.1, inputs=[0.2]))))
    path = tmp_path / f"A.{RUN}.2.ckpt"
    saved = decode(path.read_bytes())
    assert isinstance(saved, Checkpoint) and (saved.state, saved.run_id) == (2, RUN) and saved.reply
    restored = decode(service.handle(encode(RestoreRequest(run_id=RUN, state=2))))
    assert isinstance(restored, RestoreReply)
    # the same checkpoint as an earlier version wrote it: a plain map without kind
    path.write_bytes(msgpack.packb({"run": RUN, "state": 2, "data": saved.data, "reply": saved.reply,
                                    "attempt": 0}, use_bin_type=True))
    again = decode(service.handle(encode(RestoreRequest(run_id=RUN, state=2))))
    assert isinstance(again, RestoreReply) and again.derivatives == restored.derivatives

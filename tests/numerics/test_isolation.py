"""The numerics (and the package root) import only numpy and the standard library.

Checked in a fresh interpreter, since this test process has long since imported everything.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("zenoh", "msgpack", "pydantic")

CHECK = """
import sys
import {module}
heavy = {heavy!r}
loaded = sorted(m for m in sys.modules if m.split(".")[0] in heavy)
if loaded:
    sys.exit("importing {module} loaded: " + ", ".join(loaded))
"""


@pytest.mark.parametrize("module", ["cosim_bus.numerics", "cosim_bus", "cosim_bus.errors"])
def test_import_loads_no_transport_or_schema_libraries(module):
    proc = subprocess.run([sys.executable, "-c", CHECK.format(module=module, heavy=HEAVY)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_the_check_itself_can_fail():
    """The probe reports a heavy import when there is one (here: the codec pulls pydantic and msgpack)."""
    proc = subprocess.run([sys.executable, "-c", CHECK.format(module="cosim_bus.protocol.codec", heavy=HEAVY)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "pydantic" in proc.stderr and "msgpack" in proc.stderr

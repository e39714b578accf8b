"""Test-only variants of the electrical suppliers (loaded by path, like any supplier file)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from cosim_bus import Subsystem

_PATH = Path(__file__).resolve().parents[2] / "services" / "electric.py"
_spec = importlib.util.spec_from_file_location("junction_test_electric", _PATH)
assert _spec is not None and _spec.loader is not None
electric = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(electric)
sys.modules.setdefault("junction_test_electric", electric)


class CapacitiveNoJacobian(electric.CapacitiveBranch):  # type: ignore[name-defined,misc]
    """The same capacitor, but it offers no analytic d y^(q)/du: the coordinator differences it."""

    top_jacobian = Subsystem.top_jacobian

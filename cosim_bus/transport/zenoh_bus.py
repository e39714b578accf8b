"""The Eclipse Zenoh bus. ``cosim_bus/transport/`` is the only code of cosim-bus that imports ``zenoh``; this
module gathers its parts, one module per role:

* :mod:`~cosim_bus.transport.bus_session`: :class:`BusOptions` and :func:`open_session` (mode, connect,
  listen, a JSON5 config file, multicast scouting off unless asked for; Zenoh's errors turned into
  :class:`~cosim_bus.errors.TransportError`), :func:`linked`;
* :mod:`~cosim_bus.transport.bus_host`: the supplier's side, :class:`ServiceHost` (queryables for describe,
  step and top, a liveliness token, a publication of every step reply) and :class:`BatchHost`;
* :mod:`~cosim_bus.transport.bus_client`: the coordinator's side, :class:`ZenohTransport` (one querier per
  subsystem and phase; every reply is counted, so silence is detected, not assumed), and
  :func:`wait_for_subsystems`, :class:`AliveEverywhere`, :func:`alive_subsystems`, :func:`send_stop`;
* :mod:`~cosim_bus.transport.bus_monitor`: :class:`RunMonitor` and :func:`watch_run`, the run's status and
  rows as protocol messages for ``cosim watch``.
"""

from __future__ import annotations

from .bus_client import AliveEverywhere, ZenohTransport, alive_subsystems, send_stop, wait_for_subsystems
from .bus_host import BatchHost, ServiceHost
from .bus_monitor import RunMonitor, coordinator_present, declare_coordinator, watch_run
from .bus_session import BusOptions, linked, open_session, zenoh_config

__all__ = ["coordinator_present", "declare_coordinator", "BusOptions", "open_session", "zenoh_config", "ServiceHost",
           "BatchHost", "ZenohTransport",
           "RunMonitor", "wait_for_subsystems", "AliveEverywhere", "alive_subsystems", "linked", "send_stop",
           "watch_run"]

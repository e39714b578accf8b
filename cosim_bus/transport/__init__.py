"""Transports: one interface, an in-memory implementation, and (separately) the Zenoh bus."""

from .base import Phase, Transport
from .memory import MemoryTransport

__all__ = ["MemoryTransport", "Phase", "Transport"]

"""Fixtures of the security tests: a certificate authority per test, routers and services started as ``cosim``
commands on free loopback ports (multicast scouting off), each process ended by its PID."""

from __future__ import annotations

from pathlib import Path

import pytest

from ..bus.conftest import Processes, free_port, procs, router, wait_port  # noqa: F401  (fixtures used by these tests)
from .certs import Authority, Identity


class PKI:
    """One CA and the identities of a run: router, coordinator, suppliers A and B, and strangers."""

    def __init__(self, folder: Path) -> None:
        self.ca = Authority(folder / "ca", "ca")
        self.ids: dict[str, Identity] = {}

    def __getitem__(self, cn: str) -> Identity:
        if cn not in self.ids:
            self.ids[cn] = self.ca.issue(cn)
        return self.ids[cn]

    def flags(self, cn: str) -> list[str]:
        """``--tls-ca --tls-cert --tls-key`` of identity ``cn`` (mutual TLS)."""
        ident = self[cn]
        return ["--tls-ca", str(self.ca.ca), "--tls-cert", str(ident.cert), "--tls-key", str(ident.key)]


@pytest.fixture
def pki(tmp_path: Path) -> PKI:
    return PKI(tmp_path / "pki")


def start_router(processes: Processes, *args: str) -> str:
    """A ``cosim router`` listening on tls/127.0.0.1:PORT (with ``args``, e.g. its TLS flags); its locator."""
    port = free_port()
    locator = f"tls/127.0.0.1:{port}"
    processes.start(["router", "--listen", locator, *args], "router")
    wait_port(port)
    return locator

"""What the commands say when the bus does not hold what they look for: subsystems on another run or under
another name, a service or a watcher with nothing reachable, a watched run that never shows up.

Every router and service here is started by the test on a free loopback port and ended by its PID.
"""

from __future__ import annotations

import queue
import subprocess
import threading
import time
from pathlib import Path

from cosim_bus.config import load_system
from cosim_bus.runtime.distributed import _missing_message
from cosim_bus.transport.zenoh_bus import BusOptions

from .conftest import COSIM, ROOT, Processes, cosim, free_port, wait_port

A = "services/paper_a.py:SubsystemA"
B = "services/paper_b.py:SubsystemB"
FIG6A = "examples/paper/fig6a.toml"


def _served(procs: Processes, router: str, *services: tuple[str, str, str]) -> None:
    """Start ``cosim serve TARGET --name NAME --run RUN`` for each (target, name, run), and wait until a
    coordinator on each run would see them all (a watcher's run that does not exist: it only waits)."""
    for target, name, run in services:
        procs.start(["serve", target, "--name", name, "--run", run, "--connect", router], f"{run}-{name}")
    deadline = time.monotonic() + 30
    while not all("waiting for requests" in procs.log(f"{run}-{name}") for _, name, run in services):
        assert time.monotonic() < deadline, [procs.log(f"{run}-{name}") for _, name, run in services]
        time.sleep(0.1)
    time.sleep(0.5)  # the tokens reach the router


def test_a_mistyped_run_is_told_with_what_the_bus_has(procs: Processes, router, tmp_path):
    _served(procs, router, (A, "A", "demo"), (B, "B", "demo"))
    proc = cosim("coordinate", FIG6A, "--connect", router, "--run", "dmeo", "--out", str(tmp_path / "out"),
                 "--wait", "2")
    assert proc.returncode == 1
    message = proc.stderr.strip()
    assert message == (
        "cosim: subsystems A, B not found on run 'dmeo' after 2 s (found: none). On the bus: run 'demo' has A, B. "
        "Did you mean --run demo? Else start them on run 'dmeo' with: "
        f"cosim serve services/paper_a.py:SubsystemA --name A --run dmeo --connect {router}; "
        f"cosim serve services/paper_b.py:SubsystemB --name B --run dmeo --connect {router}")
    # and the same for a watcher of the mistyped run: it saw nothing of it, exit code 1
    watch = cosim("watch", "dmeo", "--connect", router, "--timeout", "2")
    assert watch.returncode == 1, watch.stdout + watch.stderr
    assert watch.stderr.strip() == (
        "cosim watch: timeout after 2 s without any status of run 'dmeo': no coordinator published one (is "
        "`cosim coordinate ... --run dmeo` running?); on the bus: run 'demo' has A, B; did you mean cosim watch demo?")


def test_a_mistyped_name_and_another_run_are_told(procs: Processes, router, tmp_path):
    # A on the run; B served as "b" on it, and as B on another run
    _served(procs, router, (A, "A", "demo"), (B, "b", "demo"), (B, "B", "demo2"))
    proc = cosim("coordinate", FIG6A, "--connect", router, "--run", "demo", "--out", str(tmp_path / "out"),
                 "--wait", "2")
    assert proc.returncode == 1
    assert proc.stderr.strip() == (
        "cosim: subsystem B not found on run 'demo' after 2 s (found: A). Found 'b' on run 'demo': is it B (names "
        "are case-sensitive)? On the bus: run 'demo2' has B. B is on run 'demo2': started with --run demo2 instead "
        "of --run demo? Start it with: "
        f"cosim serve services/paper_b.py:SubsystemB --name B --run demo --connect {router}")


def test_under_tls_the_hint_is_a_client_with_its_certificate_and_the_acl_is_named():
    system = load_system(ROOT / FIG6A)
    bus = BusOptions(mode="client", connect=("tls/router.example.com:7447",))
    one = _missing_message(system, bus, "demo", ["B"], ["A"], 30, alone=False, seen={("demo", "A")})
    assert one == (
        "subsystem B not found on run 'demo' after 30 s (found: A). Under access control a service whose "
        "certificate's identity is not allowed for subsystem B cannot declare itself, so nothing of it is seen: "
        "if it runs, check that its certificate's CN is the identity the router's ACL gives subsystem B (B, unless "
        "--supplier B=ID gave another; cosim acl examples/paper/fig6a.toml --run demo names it). Start it with: "
        "cosim serve services/paper_b.py:SubsystemB --name B --run demo --mode client --connect "
        "tls/router.example.com:7447 --tls-ca CA --tls-cert CERT --tls-key KEY")
    both = _missing_message(system, bus, "demo", ["A", "B"], [], 30, alone=False)
    assert "check that each one's certificate's CN is the identity the router's ACL gives its subsystem" in both
    assert ("Seeing none at all, check this coordinator's certificate too: its CN must be the ACL's coordinator "
            "identity (coordinator, unless --coordinator ID gave another), else the router shows it nothing.") in both
    assert both.endswith("--name B --run demo --mode client --connect tls/router.example.com:7447 --tls-ca CA "
                         "--tls-cert CERT --tls-key KEY")
    # plain tcp: as before, no client mode and no TLS flags
    tcp = _missing_message(system, BusOptions(connect=("tcp/127.0.0.1:7447",)), "demo", ["B"], ["A"], 30,
                           alone=False)
    assert tcp.endswith("Start it with: cosim serve services/paper_b.py:SubsystemB --name B --run demo "
                        "--connect tcp/127.0.0.1:7447") and "access control" not in tcp


class _Lines:
    """The output lines of a process as they come, read with a deadline."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: queue.Queue[str] = queue.Queue()
        assert proc.stdout is not None
        stdout = proc.stdout
        self.reader = threading.Thread(target=lambda: [self.lines.put(line.rstrip("\n")) for line in stdout],
                                       daemon=True)
        self.reader.start()

    def next(self, timeout: float) -> str:
        return self.lines.get(timeout=timeout)

    def close(self) -> None:
        """End the process (by its PID) and its pipe."""
        if self.proc.poll() is None:
            self.proc.terminate()
        self.proc.wait(10)
        self.reader.join(10)
        assert self.proc.stdout is not None
        self.proc.stdout.close()


def test_a_peer_service_says_when_nothing_is_reachable_and_when_it_is(procs: Processes, tmp_path: Path):
    locator = f"tcp/127.0.0.1:{free_port()}"
    serve = subprocess.Popen(COSIM + ["serve", A, "--name", "A", "--run", "peer", "--connect", locator], cwd=ROOT,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    procs.procs.append(serve)
    lines = _Lines(serve)
    try:
        assert "(mode peer; connect " in lines.next(30)
        t0 = time.monotonic()
        assert lines.next(10) == (f"cosim serve: nothing reachable at {locator} yet; is a router running there "
                                  f"(cosim router --listen {locator})?")
        assert 1.5 < time.monotonic() - t0 < 5  # after about 2 s
        procs.start(["router", "--listen", locator], "router")
        assert lines.next(30) == f"cosim serve: connected to {locator}"
    finally:
        lines.close()


def test_a_watcher_that_never_sees_its_run_exits_1(tmp_path: Path):
    locator = f"tcp/127.0.0.1:{free_port()}"
    proc = cosim("watch", "demo", "--connect", locator, "--timeout", "4")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert proc.stdout.splitlines() == [
        "cosim watch: run 'demo'; waiting for status ...",
        f"cosim watch: nothing reachable at {locator} yet; is a router running there (cosim router --listen "
        f"{locator})?"]
    assert proc.stderr.strip() == (f"cosim watch: timeout after 4 s without any status of run 'demo': nothing was "
                                   f"reachable at {locator}; is a router running there (cosim router --listen "
                                   f"{locator})?")


def test_under_access_control_a_service_with_another_identity_is_unseen_and_the_hint_says_why(procs: Processes,
                                                                                              tmp_path: Path):
    from ..security.certs import Authority

    ca = Authority(tmp_path / "pki", "ca")

    def flags(cn: str) -> list[str]:
        ident = ca.issue(cn)
        return ["--tls-ca", str(ca.ca), "--tls-cert", str(ident.cert), "--tls-key", str(ident.key)]

    acl = tmp_path / "acl.json5"
    assert cosim("acl", FIG6A, "--run", "sec", "--out", str(acl)).returncode == 0
    port = free_port()
    locator = f"tls/127.0.0.1:{port}"
    procs.start(["router", "--config", str(acl), "--listen", locator, *flags("router")], "router")
    wait_port(port)
    for name, target, cn in (("A", A, "A"), ("B", B, "mallory")):  # B's service holds another identity
        procs.start(["serve", target, "--name", name, "--run", "sec", "--mode", "client", "--connect", locator,
                     *flags(cn)], f"sec-{name}")
    deadline = time.monotonic() + 30
    while not all("waiting for requests" in procs.log(f"sec-{n}") for n in "AB"):
        assert time.monotonic() < deadline, procs.log("sec-A") + procs.log("sec-B")
        time.sleep(0.1)
    proc = cosim("coordinate", FIG6A, "--run", "sec", "--mode", "client", "--connect", locator,
                 *flags("coordinator"), "--out", str(tmp_path / "out"), "--wait", "3")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert proc.stderr.strip() == (
        "cosim: subsystem B not found on run 'sec' after 3 s (found: A). Under access control a service whose "
        "certificate's identity is not allowed for subsystem B cannot declare itself, so nothing of it is seen: if "
        "it runs, check that its certificate's CN is the identity the router's ACL gives subsystem B (B, unless "
        "--supplier B=ID gave another; cosim acl examples/paper/fig6a.toml --run sec names it). Start it with: "
        "cosim serve services/paper_b.py:SubsystemB --name B --run sec --mode client --connect "
        f"{locator} --tls-ca CA --tls-cert CERT --tls-key KEY")

"""Processes on the bus: a supplier's service, the coordinator against running services, and the
embedded default that starts a router, one process per subsystem and the coordinator on this machine.

The embedded run starts each subsystem with the very ``cosim serve`` command a supplier runs on their own
machine, so what is tested locally is what runs remotely.

Signals: SIGTERM and SIGHUP stop a run as Ctrl-C does (:class:`~.signals.StopSignals`); the services a run
starts end with it, even when it is killed (:func:`~.signals.die_with_parent`).
"""

from __future__ import annotations

import difflib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, SubsystemUnavailable, TransportError
from ..transport.zenoh_bus import (
    BatchHost,
    BusOptions,
    RunMonitor,
    ServiceHost,
    ZenohTransport,
    alive_subsystems,
    coordinator_present,
    declare_coordinator,
    linked,
    open_session,
    send_stop,
    wait_for_subsystems,
)
from .exchange import FaultPolicy
from .loader import load_class
from .results import RunSummary, write_summary
from .resume import CHECKPOINT
from .service import QueryBudget, SubsystemService
from .signals import StopSignals, die_with_parent, on_stop_signals

if TYPE_CHECKING:  # a service process (serve) loads neither the coordinator nor the system file's models
    from ..config import SystemFile
    from .coordinator import Coordinator, Progress

__all__ = ["serve", "coordinate", "run_embedded", "free_port", "DEFAULT_RUN", "Reachability", "router_command",
           "runs_seen", "remove_checkpoints"]

#: The run id services and coordinator use when none is given.
DEFAULT_RUN = "default"

Report = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


#: A service's lease on its link, in ms: if it hangs, its liveliness token goes within about 2 s.
SERVICE_LEASE_MS = 2000
#: The most seconds a stopping service waits for its session to close before it ends anyway.
TEARDOWN_S = 10.0


# -- reachability ------------------------------------------------------------------------------------------
def router_command(locator: str) -> str:
    """The command that starts a router at ``locator`` (with the TLS flags as placeholders for tls/)."""
    tls = " --tls-ca CA --tls-cert CERT --tls-key KEY" if locator.startswith("tls/") else ""
    return f"cosim router --listen {locator}{tls}"


class Reachability:
    """Tells, once ``after`` seconds have passed with nothing reachable at the locators a session was given to
    connect to, that nothing is, and tells again when something is (``cosim serve``, ``cosim watch``: a peer
    keeps retrying silently). Call :meth:`check` now and then."""

    def __init__(self, session: Any, endpoints: Sequence[str], who: str, report: Report,
                 after: float = 2.0) -> None:
        self.session = session
        self.endpoints = list(endpoints)
        self.who = who
        self.report = report
        self.since = time.monotonic() + after
        self.alone = False  # told that nothing is reachable, not yet that something is
        self.reached = False  # ever connected

    def check(self) -> None:
        if not self.endpoints:
            return
        now_linked = linked(self.session)
        if time.monotonic() >= self.since and now_linked == self.alone:
            self.alone = not self.alone
            where = ", ".join(self.endpoints)
            self.report(f"{self.who}: nothing reachable at {where} {'any more' if self.reached else 'yet'}; is a "
                        f"router running there ({router_command(self.endpoints[0])})?" if self.alone else
                        f"{self.who}: connected to {where}")
        self.reached = self.reached or now_linked


def serve(target: str, name: str | Sequence[str], run_id: str, bus: BusOptions, *, publish: bool = True,
          report: Report = print, state_dir: Path | None = None, budget: QueryBudget | None = None,
          parent_pid: int | None = None) -> int:
    """Serve the class named by ``target`` as subsystem ``name`` until stopped (stop message, SIGTERM,
    SIGINT or SIGHUP; then it returns 0).

    Several names serve several instances of the class from this one process (a supplier's identical
    parts), each with its own state, queryables and liveliness token; their step and top requests can
    also come in one query to the process's batch queryable. The service answers only run
    ``run_id``. With ``state_dir``, a class that can save and restore its state is checkpointed there after
    every step, so that a restarted service can resume the run; ``budget`` caps the z-queries it answers
    (the supplier's guard against model extraction). With ``parent_pid`` (``cosim run`` passes its own), the
    service stops when that process, its parent, ends, however it ends; it returns 1 if it has already.
    """
    if parent_pid is not None and not die_with_parent(parent_pid):
        report(f"cosim serve: the process that started it (pid {parent_pid}) is not its parent (pid "
               f"{os.getppid()}): it has ended, or --parent-pid is wrong; not serving")
        return 1
    names = [name] if isinstance(name, str) else list(name)
    cls = load_class(target, Path.cwd(), field="TARGET")
    batch = names[0] if len(names) > 1 else None  # several subsystems: their requests may come in one query
    try:
        services = [SubsystemService(cls, n, state_dir=state_dir, run_id=run_id, budget=budget, batch=batch)
                    for n in names]
    except OSError as exc:  # the checkpoint folder
        raise ConfigError(f"--state-dir {state_dir}: cannot use it as the folder of checkpoints ({exc.strerror}); "
                          "give a directory this service may write") from None
    if not bus.config_file:
        bus = replace(bus, extra=(("transport/link/tx/lease", SERVICE_LEASE_MS), *bus.extra))
    session = open_session(bus, report)
    with session, ExitStack() as stack:
        hosts = [ServiceHost(session, s, run_id, publish=publish) for s in services]
        if batch is not None:  # before the hosts' liveliness tokens say they are there
            stack.enter_context(BatchHost(session, hosts, run_id))
        for host in hosts:
            stack.enter_context(host)

        def on_signal(signum: int, _frame: Any) -> None:
            for host in hosts:
                host.stop()

        on_stop_signals(on_signal)
        limits = f"; budget: {budget.describe()}" if budget is not None and budget != QueryBudget() else ""
        report(f"cosim serve: {', '.join(names)} = {target} on run {run_id!r} ({bus.describe()}){limits}; "
               "waiting for requests")
        reach = Reachability(session, bus.connect, "cosim serve", report)
        done = threading.Event()
        if parent_pid is not None:
            def orphaned() -> None:
                # whatever the main thread waits in (a call to a router that went with its parent), a service
                # whose parent has ended ends within the teardown's bound and a little more
                while not done.wait(0.5):
                    if os.getppid() != parent_pid:
                        if not done.wait(TEARDOWN_S + 5.0):
                            for service in services:
                                report(f"cosim serve: {service.name} stopped after {service.served} requests; the "
                                       f"process that started it (pid {parent_pid}) has ended, and the service "
                                       f"could not end by itself within {TEARDOWN_S + 5.0:g} s")
                            sys.stdout.flush()
                            os._exit(0)
                        return

            threading.Thread(target=orphaned, name="orphaned", daemon=True).start()
        while not any(host.wait(0.5 / len(hosts)) for host in hosts):
            reach.check()
            if parent_pid is not None and os.getppid() != parent_pid:
                report(f"cosim serve: the process that started it (pid {parent_pid}) has ended; stopping")
                break
        closed = threading.Event()

        def stopped(note: str = "") -> None:
            for service in services:
                refused = f" ({service.refused_over_budget} refused over budget)" if limits else ""
                report(f"cosim serve: {service.name} stopped after {service.served} requests{refused}{note}")

        def bounded_teardown() -> None:
            # undeclaring and closing the session can wait long for a router that is gone (its parent, killed,
            # was the router): the service has nothing left to keep, so it ends without waiting past the bound
            if not closed.wait(TEARDOWN_S):
                stopped(f"; its session did not close within {TEARDOWN_S:g} s (the router is gone), so it ends "
                        "without waiting for it")
                sys.stdout.flush()
                os._exit(0)

        threading.Thread(target=bounded_teardown, name="teardown", daemon=True).start()
    closed.set()
    done.set()
    stopped()
    return 0


def coordinate(system: SystemFile, bus: BusOptions, run_id: str, out_dir: Path, *, wait: float = 10.0,
               timeout: float = 2.0, faults: FaultPolicy | None = None,
               progress: Progress | None = None, report: Report = _quiet,
               stop_services: bool = False, session: Any = None,
               abort: Callable[[], str | None] | None = None,
               on_ready: Callable[[Coordinator], None] | None = None,
               restart: Callable[[str], None] | None = None,
               resume: Mapping[str, Any] | None = None) -> tuple[Coordinator, RunSummary]:
    """Run the coordinator (BCC) against services already on the bus.

    Where every subsystem keeps checkpoints and the step is fixed, the coordinator's own state after every
    step is kept in ``out_dir/state`` (:mod:`.resume`) while the run goes; with ``resume`` (such a checkpoint)
    the services are restored to its step and the run goes on from there.

    Waits up to ``wait`` seconds for every subsystem's liveliness token, handshakes, runs, and (with
    ``stop_services``) tells the services to stop at the end.

    Raises
    ------
    SubsystemUnavailable
        Naming the subsystems still missing after ``wait`` seconds (before step 0).
    ConfigError
        When a subsystem's description does not fit the system file (before step 0).
    """
    from .coordinator import Coordinator

    names = [s.name for s in system.settings.subsystems]
    own = session is None
    session = session if session is not None else open_session(bus, report)
    claim = None
    try:
        if own:
            # a run has one coordinator: a second one on the same run would describe its services anew mid-run
            if coordinator_present(session, run_id):
                raise ConfigError(f"--run {run_id}: another coordinator is running run {run_id!r} on this bus (its "
                                  "liveliness token is there); a run has one coordinator: give another --run, or "
                                  "wait for that run to end")
            claim = declare_coordinator(session, run_id)
            report(f"  joined the bus ({bus.describe()}); looking for {', '.join(names)} on run {run_id!r}")
        during: set[tuple[str, str]] = set()  # what was alive on the bus while waiting, on any run
        found = wait_for_subsystems(session, run_id, names, wait, report, abort=abort, endpoints=bus.connect,
                                    elsewhere=during)
        missing = [n for n in names if n not in found]
        if missing:
            alone = bool(bus.connect) and not linked(session)
            seen = set() if alone else during | alive_subsystems(session, timeout=1.0, runs=[run_id])
            raise SubsystemUnavailable(_missing_message(system, bus, run_id, missing, found, wait, alone=alone,
                                                        seen=seen),
                                       subsystem=missing[0])
        transport = ZenohTransport(session, run_id, names, timeout, is_router=bus.mode == "router")
        co = Coordinator(system.settings, transport, run_id=run_id, transport_name="zenoh", faults=faults,
                         report=report, restart=restart)
        for attempt in range(5):  # a token can arrive just before its queryables are routable
            try:
                co.handshake()
                break
            except SubsystemUnavailable:
                if attempt == 4:
                    raise
                time.sleep(0.1 * 2**attempt)
        assert co.plan is not None
        if on_ready is not None:
            on_ready(co)
        if resume is not None:
            co.restore(int(resume["steps"]))
        checkpoint = None
        if not system.settings.run.adaptive and all(d.capabilities.checkpoints for d in co.descriptions.values()):
            (out_dir / "state").mkdir(parents=True, exist_ok=True)
            checkpoint = co.checkpoint = out_dir / "state" / CHECKPOINT
        monitor = RunMonitor(session, run_id, co.columns())
        try:
            summary = co.run(out_dir, progress, monitor, resume=resume)
        finally:
            monitor.close()
            if stop_services:
                send_stop(session, run_id)
            transport.close()
        if checkpoint is not None:  # the run ended: nothing resumes it
            checkpoint.unlink(missing_ok=True)
            try:
                checkpoint.parent.rmdir()  # state/, where nothing else is in it
            except OSError:
                pass
        return co, summary
    finally:
        if claim is not None:
            try:
                claim.undeclare()
            except Exception:  # a session already closed by a lost router: the token went with it
                pass
        if own:
            session.close()


def _embedded_router(tries: int = 5) -> tuple[Any, str]:
    """The session of ``cosim run``'s own router on a free loopback port, and its locator. A port found free
    can be taken before the router binds it (another ``cosim run`` starting at the same moment, as in a
    parameter sweep): then the next free port is tried."""
    for attempt in range(tries):
        locator = f"tcp/127.0.0.1:{free_port()}"
        try:
            return open_session(BusOptions(mode="router", listen=(locator,))), locator
        except TransportError as exc:
            if "in use" not in str(exc) or attempt == tries - 1:
                raise
    raise AssertionError("unreachable")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _missing_message(system: SystemFile, bus: BusOptions, run_id: str, missing: Sequence[str],
                     found: Iterable[str], wait: float, alone: bool,
                     seen: Iterable[tuple[str, str]] = ()) -> str:
    """What to do about subsystems not found before step 0, from what the coordinator did see on the bus
    (``seen``: the (run, name) pairs alive there): subsystems alive on other runs (a run id mistyped here or
    there), names on this run close to a missing one (a --name mistyped), under TLS what access control hides;
    then the commands that start them, runnable from here; first the router, when the session reached
    nothing at the locators it was given."""
    names = [s.name for s in system.settings.subsystems]
    many = len(missing) > 1
    text = (f"subsystem{'s' if many else ''} {', '.join(missing)} not found on run {run_id!r} "
            f"after {wait:g} s (found: {', '.join(sorted(found)) or 'none'}).")
    if alone:
        text += (f" Nothing was reachable at {', '.join(bus.connect)}: start a router there first "
                 f"({router_command(bus.connect[0])}), or check the address.")
    by_run: dict[str, set[str]] = {}
    for run, name in seen:
        by_run.setdefault(run, set()).add(name)
    strangers = sorted(by_run.pop(run_id, set()) - set(names))  # on this run, but not in the system file
    for n in missing:
        close = _close_name(n, strangers)
        if close:
            text += (f" Found {close!r} on run {run_id!r}: is it {n}"
                     + (" (names are case-sensitive)?" if close.lower() == n.lower() else "?"))
    guess = ""
    if by_run:
        runs = runs_seen(by_run)
        text += " On the bus: " + "; ".join(f"run {r!r} has {_some(sorted(by_run[r]))}" for r in runs[:5]) + (
            f"; and {len(runs) - 5} more runs" if len(runs) > 5 else "") + "."
        ours = [r for r in runs if by_run[r] & set(names)]  # runs with subsystems of this system
        if not set(found):  # nothing of the system here: this run id is the odd one
            guess = next(iter(difflib.get_close_matches(run_id, ours, n=1)), "") or next(
                (r for r in ours if set(missing) <= by_run[r]), "")
            if guess:
                text += f" Did you mean --run {guess}?"
        else:  # the others are here: those elsewhere were started with another --run
            for r in ours:
                there = [n for n in missing if n in by_run[r]]
                if there:
                    text += (f" {', '.join(there)} {'are' if len(there) > 1 else 'is'} on run {r!r}: "
                             f"started with --run {r} instead of --run {run_id}?")
    connect = f" --connect {bus.connect[0]}" if bus.connect else ""
    tls = bool(bus.connect) and bus.connect[0].startswith("tls/")
    if tls:  # as docs/security.md starts a supplier: a client, with its own certificate
        connect = f" --mode client{connect} --tls-ca CA --tls-cert CERT --tls-key KEY"
        acl = f"cosim acl {_path_from_here(system)} --run {run_id}"
        if many:
            text += (" Under access control a service whose certificate's identity is not allowed for its "
                     "subsystem cannot declare itself, so nothing of it is seen: if they run, check that each "
                     "one's certificate's CN is the identity the router's ACL gives its subsystem (by default "
                     f"the subsystem's name, unless --supplier NAME=ID gave another; {acl} names them).")
        else:
            text += (f" Under access control a service whose certificate's identity is not allowed for subsystem "
                     f"{missing[0]} cannot declare itself, so nothing of it is seen: if it runs, check that its "
                     f"certificate's CN is the identity the router's ACL gives subsystem {missing[0]} "
                     f"({missing[0]}, unless --supplier {missing[0]}=ID gave another; {acl} names it).")
        if not set(found):
            text += (" Seeing none at all, check this coordinator's certificate too: its CN must be the ACL's "
                     "coordinator identity (coordinator, unless --coordinator ID gave another), else the router "
                     "shows it nothing.")
    hints = "; ".join(f"cosim serve {_target_from_here(system.settings.subsystem(n).source, system.base_dir)} "
                      f"--name {n} --run {run_id}{connect}" for n in missing)
    them = "them" if many else "it"
    start = f"Else start {them} on run {run_id!r} with" if guess else f"Start {them} with"
    return f"{text} {start}: {hints}"


def runs_seen(by_run: dict[str, set[str]]) -> list[str]:
    """The runs of ``by_run`` (run -> names alive on it), those with the most subsystems first."""
    return sorted(by_run, key=lambda r: (-len(by_run[r]), r))


def _close_name(name: str, candidates: Sequence[str]) -> str:
    """The candidate most like ``name``: the same but for case, else the closest by difflib; "" if none."""
    same = [c for c in candidates if c.lower() == name.lower()]
    if same:
        return same[0]
    lowered = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=1)
    return lowered[close[0]] if close else ""


def _some(items: list[str]) -> str:
    """A list for one line of a message: all of it up to 6 items, else the first three and the last."""
    return ", ".join(items) if len(items) <= 6 else ", ".join(items[:3]) + f", ..., {items[-1]} ({len(items)})"


def _path_from_here(system: SystemFile) -> str:
    """The system file's path as given from the current directory (SYSTEM.toml for a dict's system)."""
    if system.path is None:
        return "SYSTEM.toml"
    try:
        return str(system.path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(system.path)


def _target_from_here(source: str, base_dir: Path) -> str:
    """A subsystem's source as ``cosim serve`` takes it from the current directory (a file path in the
    system file is relative to the file)."""
    target = _absolute_target(source, base_dir)
    location, sep, cls = target.rpartition(":") if not target.lower().endswith(".fmu") else (target, "", "")
    if not Path(location).is_absolute():  # a module
        return target
    try:
        return f"{Path(location).relative_to(Path.cwd())}{sep}{cls}"
    except ValueError:
        return target


def _absolute_target(source: str, base_dir: Path) -> str:
    if source.lower().endswith(".fmu"):
        path = Path(source)
        return str((path if path.is_absolute() else base_dir / path).resolve())
    location, _, cls = source.rpartition(":")
    if location.endswith(".py") or "/" in location or "\\" in location:
        path = Path(location)
        return f"{(path if path.is_absolute() else base_dir / path).resolve()}:{cls}"
    return source


def run_embedded(system: SystemFile, out_dir: Path, *, wait: float = 30.0, timeout: float = 2.0,
                 faults: FaultPolicy | None = None, progress: Progress | None = None, report: Report = _quiet,
                 child_mode: str = "client", group_by_source: bool = False,
                 on_ready: Callable[[Coordinator], None] | None = None,
                 resume: Mapping[str, Any] | None = None) -> tuple[Coordinator, RunSummary]:
    """The one-machine default: the coordinator's session is the router, each subsystem a child process.

    Each child runs ``cosim serve TARGET --name NAME --run RUN --connect tcp/127.0.0.1:PORT``; its output
    goes to ``out_dir/logs/NAME.log``. With ``group_by_source``, the subsystems of one source share one
    child (``--name A --name B ...``), as a supplier hosting many identical parts would run them. Every
    child is stopped at the end (stop message, then SIGTERM, then SIGKILL), by its PID.

    A child whose class can save and restore its state keeps checkpoints in ``out_dir/state`` (the last three
    states of each subsystem, ``NAME.RUN.STATE.ckpt``), from which a restarted child resumes the run. They
    serve only while the run is going: once its children have ended, nothing can resume it, and they are
    removed (the folder too, when nothing else is in it), as is whatever an earlier run left there.
    """
    from .coordinator import new_run_id

    for s in system.settings.subsystems:  # fail fast, before any process starts
        load_class(s.source, system.base_dir, field=f"subsystem.{s.name}.source")
    out_dir.mkdir(parents=True, exist_ok=True)
    logs = out_dir / "logs"
    logs.mkdir(exist_ok=True)
    state = out_dir / "state"
    if resume is None:
        remove_checkpoints(state)  # an earlier run's: no run resumes from them
    run_id = new_run_id() if resume is None else str(resume["run_id"])  # a resumed run: its services' own
    session, locator = _embedded_router()
    bus = BusOptions(mode="router", listen=(locator,))
    children: list[tuple[str, subprocess.Popen[bytes], Path]] = []
    commands: dict[str, list[str]] = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")

    def start(name: str) -> None:
        log_path = logs / f"{name}.log"
        with open(log_path, "ab") as log, StopSignals.held():  # not started, or started and known
            proc = subprocess.Popen(commands[name], stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, env=env, cwd=system.base_dir)
            children.append((name, proc, log_path))

    # one child per subsystem, or per source: the child is known by its first subsystem's name
    groups: dict[str, list[str]] = {}
    for s in system.settings.subsystems:
        key = _absolute_target(s.source, system.base_dir) if group_by_source else s.name
        groups.setdefault(key, []).append(s.name)
    child_of = {name: members[0] for members in groups.values() for name in members}

    def restart(name: str) -> None:
        child = child_of[name]
        for n, proc, _ in children:
            if n == child and proc.poll() is None:
                proc.kill()  # hung rather than gone: make room for the new one
                proc.wait()
        start(child)
        report(f"  restarted {child} (pid {children[-1][1].pid})")

    grace = 0.5
    try:
        for key, members in groups.items():
            target = key if group_by_source else _absolute_target(system.settings.subsystem(key).source,
                                                                  system.base_dir)
            commands[members[0]] = [sys.executable, "-m", "cosim_bus.cli", "serve", target,
                                    *[arg for n in members for arg in ("--name", n)], "--run", run_id,
                                    "--connect", locator, "--mode", child_mode,
                                    "--state-dir", str(state.resolve()),
                                    "--parent-pid", str(os.getpid())]
            (logs / f"{members[0]}.log").write_bytes(b"")
            start(members[0])
        report(f"  router on {locator}; started " +
               ", ".join(f"{n} (pid {p.pid})" for n, p, _ in children))

        def abort() -> str | None:
            return next((_how_it_ended(name, children, " before the run started") for name, proc, _ in children
                         if proc.poll() is not None), None)

        co, summary = coordinate(system, bus, run_id, out_dir, wait=wait, timeout=timeout, faults=faults, resume=resume,
                                 progress=progress, report=report, stop_services=True, session=session,
                                 abort=abort, on_ready=on_ready, restart=restart)
        if summary.status != "completed" and summary.subsystem in child_of:
            ended = _how_it_ended(child_of[summary.subsystem], children)
            if ended:  # the run failed because its process died: say how, and where its output is
                summary = replace(summary, message=f"{summary.message}. {ended}")
                write_summary(out_dir / "summary.json", summary)
        grace = 3.0  # told to stop by the coordinator: they end by themselves
        return co, summary
    except BaseException:
        # a signal or a failure, perhaps before the coordinator told the children that the run is over, or
        # before they could hear it: told now, and terminated soon (a service stops cleanly on SIGTERM)
        try:
            send_stop(session, run_id)
        except Exception:  # best effort: they are terminated in any case
            pass
        grace = 0.5
        raise
    finally:
        with StopSignals.held():
            _reap(children, grace)
            session.close()
            remove_checkpoints(state)  # the run is over, its services with it: nothing can resume it now


def remove_checkpoints(state_dir: Path) -> list[Path]:
    """Remove the services' checkpoints (``*.ckpt``, and ``*.tmp`` being written) from ``state_dir``, and the
    folder itself when that leaves it empty. Returns the files removed."""
    if not state_dir.is_dir():
        return []
    removed = []
    for path in sorted([*state_dir.glob("*.ckpt"), *state_dir.glob("*.tmp")]):
        try:
            path.unlink()
            removed.append(path)
        except FileNotFoundError:
            pass
    try:
        state_dir.rmdir()
    except OSError:  # something else is in it
        pass
    return removed


def _how_it_ended(name: str, children: Sequence[tuple[str, subprocess.Popen[bytes], Path]], when: str = "") -> str:
    """How the (last) service process started as ``name`` ended (``when``), with the end of its log; "" if it
    runs."""
    proc, log_path = next((p, path) for n, p, path in reversed(children) if n == name)
    code = proc.poll()
    if code is None:
        return ""
    if code < 0:
        try:
            sig = signal.Signals(-code).name
        except ValueError:
            sig = "?"
        how = f"was killed by signal {-code} ({sig}" + (
            ": if nobody killed it, check `dmesg` for the out-of-memory killer)" if -code == 9 else ")")
    else:
        how = f"exited with code {code}"
    tail = log_path.read_text(errors="replace").strip().splitlines()[-5:] if log_path.exists() else []
    where = f"its log {log_path} ends with:\n    " + "\n    ".join(tail) if tail else f"its log {log_path} is empty"
    return f"The service process of {name} (pid {proc.pid}) {how}{when}; {where}"


def _reap(children: list[tuple[str, subprocess.Popen[bytes], Path]], grace: float = 3.0) -> None:
    """End every child: ``grace`` seconds to stop by itself (told by the stop message), then SIGTERM, then
    SIGKILL; killed at once if this is interrupted (a second Ctrl-C)."""
    try:
        deadline = time.monotonic() + grace
        for _, proc, _ in children:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGCONT)  # a stopped (hung) process cannot act on SIGTERM
                proc.terminate()
        for _, proc, _ in children:
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    except BaseException:
        for _, proc, _ in children:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        raise


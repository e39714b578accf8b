"""Access control: only the coordinator's identity may query a supplier and receive its replies.

    cosim router --config acl.json5 (from `cosim acl`), mutual TLS ── tls/127.0.0.1:PORT
      ├── cosim serve paper_a.py:SubsystemA --name A   (certificate CN = A)
      ├── cosim serve paper_b.py:SubsystemB --name B   (CN = B)
      ├── intruders in this process: CN = B (the other supplier) and CN = mallory (a stranger, same CA)
      ├── cosim watch RUN                              (CN = ops, a watcher)
      └── cosim coordinate fig6a.toml                  (CN = coordinator)

The intruders get no reply from A's queryables (direct or wildcard gets), receive none of A's publications
(subscribing to ``**``), see no liveliness token, cannot answer in A's place, and cannot stop the run;
the run completes with the same results as an unsecured run.
"""

from __future__ import annotations

import json
import subprocess
import threading
from typing import Any

import numpy as np
import pytest
import zenoh

from cosim_bus.errors import TransportError
from cosim_bus.protocol import (
    BatchRequest,
    DescribeReply,
    DescribeRequest,
    StepReply,
    StepRequest,
    decode,
    encode,
    keys,
)
from cosim_bus.runtime.loader import load_class
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results
from cosim_bus.runtime.service import SubsystemService
from cosim_bus.security import Identities, TlsFiles, access_control
from cosim_bus.transport.zenoh_bus import (
    BatchHost,
    BusOptions,
    ServiceHost,
    ZenohTransport,
    open_session,
    wait_for_subsystems,
)

from ..bus.conftest import COSIM, ROOT, Processes, cosim, free_port
from ..conftest import paper_system
from .conftest import PKI, start_router

RUN = "acl"


def _load_json5(text: str) -> dict:
    return json.loads("\n".join(line for line in text.splitlines() if not line.startswith("//")))


# -- the rules ------------------------------------------------------------------------------------------
def _allowed(section: dict, subject: str) -> dict[tuple[str, str], set[str]]:
    """(flow, message) -> key expressions allowed to ``subject``."""
    rules = {r["id"]: r for r in section["rules"]}
    out: dict[tuple[str, str], set[str]] = {}
    for policy in section["policies"]:
        if subject in policy["subjects"]:
            for rid in policy["rules"]:
                r = rules[rid]
                assert r["permission"] == "allow"
                for flow in r["flows"]:
                    for msg in r["messages"]:
                        out.setdefault((flow, msg), set()).update(r["key_exprs"])
    return out


def test_rules_are_an_allow_list_scoped_by_identity():
    section = access_control([RUN], ["A", "B"], Identities(coordinator="bcc", watchers=("ops",)))
    assert section["enabled"] is True and section["default_permission"] == "deny"
    subjects = {s["id"]: s for s in section["subjects"]}
    assert subjects["coordinator"]["cert_common_names"] == ["bcc"]
    assert subjects["supplier-A"]["cert_common_names"] == ["A"]
    queryables = {name: {keys.sub_key(RUN, name, p) for p in keys.PHASES} | {keys.sub_batch(RUN, name)}
                  for name in ("A", "B")}
    a = _allowed(section, "supplier-A")
    # A receives only queries for itself, answers only on its keys, and never queries or receives replies
    assert a[("egress", "query")] == queryables["A"]
    assert a[("ingress", "reply")] == a[("ingress", "declare_queryable")] == queryables["A"]
    assert ("ingress", "query") not in a and ("egress", "reply") not in a
    assert ("egress", "put") in a and a[("egress", "put")] == {keys.ctl_stop(RUN)}  # told to stop, nothing else
    assert not any(k.startswith(f"cosim/{RUN}/sub/B/") for keys_ in a.values() for k in keys_)
    bcc = _allowed(section, "coordinator")
    assert bcc[("ingress", "query")] == queryables["A"] | queryables["B"]
    # replies: to its queries, and to its liveliness queries (the tokens it sees at start-up)
    assert bcc[("egress", "reply")] == queryables["A"] | queryables["B"] | {
        keys.sub_alive_all(RUN), keys.sub_alive(RUN, "A"), keys.sub_alive(RUN, "B")}
    ops = _allowed(section, "watcher-1")
    assert set(ops) == {("ingress", "declare_subscriber"), ("egress", "put")}
    assert ops[("egress", "put")] == {keys.bcc_key(RUN, "status"), keys.bcc_key(RUN, "row")}


def test_identities_must_be_distinct_and_names_valid():
    with pytest.raises(ValueError, match="share the identity 'A'"):
        access_control([RUN], ["A", "B"], Identities(coordinator="A"))
    with pytest.raises(ValueError, match="subsystems A, B and the coordinator share the identity 'x'"):
        access_control([RUN], ["A", "B"], Identities(coordinator="x", suppliers={"A": "x", "B": "x"}))
    with pytest.raises(ValueError, match="run id"):
        access_control(["a/b"], ["A"], Identities())
    users = access_control([RUN], ["A"], Identities(by="username"))
    assert all("usernames" in s and "cert_common_names" not in s for s in users["subjects"])
    both = access_control([RUN], ["A"], Identities(by="both"))
    assert all("usernames" in s and "cert_common_names" in s for s in both["subjects"])


def test_one_supplier_may_serve_several_subsystems_under_one_identity():
    """Parts served by one process (one certificate): one subject with the rules of all of them."""
    section = access_control([RUN], ["A", "b1", "b2"], Identities(suppliers={"b1": "acme", "b2": "acme"}))
    subjects = {s["id"]: s for s in section["subjects"]}
    assert set(subjects) == {"supplier-A", "supplier-b1", "coordinator"}
    assert subjects["supplier-b1"]["cert_common_names"] == ["acme"]
    acme = _allowed(section, "supplier-b1")
    both = {k for n in ("b1", "b2") for k in [*(keys.sub_key(RUN, n, p) for p in keys.PHASES), keys.sub_batch(RUN, n)]}
    assert acme[("egress", "query")] == acme[("ingress", "declare_queryable")] == both
    assert acme[("ingress", "liveliness_token")] == {keys.sub_alive(RUN, "b1"), keys.sub_alive(RUN, "b2")}
    assert not any("/sub/A/" in k for keys_ in acme.values() for k in keys_)


def test_a_policy_holds_its_own_rules_only():
    """Rules are listed by id: subsystem "A" does not get the rules of a subsystem "A-2"."""
    section = access_control([RUN], ["A", "A-2"], Identities())
    a = _allowed(section, "supplier-A")
    assert not any("/sub/A-2/" in k for keys_ in a.values() for k in keys_)
    assert keys.sub_key(RUN, "A-2", "step") in _allowed(section, "supplier-A-2")[("egress", "query")]



def _own_keys(name: str) -> set[str]:
    """The keys a supplier serving subsystem ``name`` alone may use."""
    return {*(keys.sub_key(RUN, name, p) for p in keys.PHASES), keys.sub_batch(RUN, name), keys.sub_alive(RUN, name),
            keys.sub_out(RUN, name), keys.ctl_stop(RUN)}


@pytest.mark.parametrize("names", [["A-2", "A"], ["A-20", "A-2", "A", "B"], ["A", "A-2", "A-20"], ["b", "a-b", "a"]])
def test_each_supplier_gets_its_own_rules_whatever_the_order_and_the_names(names):
    """A supplier's policy holds the rules of its own subsystem only, also when a subsystem whose name begins
    with its name comes before it: the same rules as in a system of that subsystem alone."""
    section = access_control([RUN], names, Identities())
    rules = {r["id"]: r for r in section["rules"]}
    for name in names:
        sid = f"supplier-{name}"
        (policy,) = [p for p in section["policies"] if p["id"] == sid]
        assert policy["subjects"] == [sid]
        alone = access_control([RUN], [name], Identities())
        (own,) = [p for p in alone["policies"] if p["id"] == sid]
        assert sorted(policy["rules"]) == sorted(own["rules"]), name
        assert all(rules[r]["id"].startswith(f"{sid}-") for r in policy["rules"])
        allowed = _allowed(section, sid)
        assert allowed == _allowed(alone, sid), name
        assert set().union(*allowed.values()) == _own_keys(name), name


def test_cosim_acl_gives_each_supplier_its_own_rules(tmp_path):
    """`cosim acl` of a system whose subsystem A-2 comes before A: each supplier reaches its own keys only."""
    system = (ROOT / "examples" / "paper" / "fig6a.toml").read_text()
    system = system.replace('name = "A"', 'name = "A-2"').replace('name = "B"', 'name = "A"')
    system = system.replace('"A.y"', '"A-2.y"').replace('"B.y"', '"A.y"').replace("../../services", f"{ROOT}/services")
    path = tmp_path / "prefixed.toml"
    path.write_text(system)
    out = tmp_path / "acl.json5"
    proc = cosim("acl", str(path), "--run", RUN, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "A-2 = A-2, A = A" in proc.stdout
    section = _load_json5(out.read_text())["access_control"]
    assert [p["id"] for p in section["policies"]] == ["supplier-A-2", "supplier-A", "coordinator"]
    for name in ("A-2", "A"):
        allowed = _allowed(section, f"supplier-{name}")
        assert set().union(*allowed.values()) == _own_keys(name), name
        assert allowed[("egress", "query")] == {*(keys.sub_key(RUN, name, p) for p in keys.PHASES),
                                                keys.sub_batch(RUN, name)}

def test_cosim_acl_writes_a_router_configuration(tmp_path):
    out = tmp_path / "acl.json5"
    proc = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--supplier", "A=supplier-a", "--watcher", "ops",
                 "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "coordinator = coordinator; A = supplier-a, B = B" in proc.stdout
    conf = _load_json5(out.read_text())
    subjects = {s["id"]: s for s in conf["access_control"]["subjects"]}
    assert subjects["supplier-A"]["cert_common_names"] == ["supplier-a"]
    assert subjects["watcher-1"]["cert_common_names"] == ["ops"]
    proc = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--supplier", "C=x", "--supplier", "oops")
    assert proc.returncode == 2
    assert "the system has no subsystem 'C'" in proc.stderr and "expected NAME=ID" in proc.stderr


def _header(text: str) -> list[str]:
    return [line[3:] for line in text.splitlines() if line.startswith("// ")]


@pytest.mark.parametrize("by", ["cert", "username", "both"])
def test_the_header_of_the_rules_names_every_identity_they_admit(tmp_path, by):
    """The coordinator, each supplier and each watcher: the names to check a refused party against."""
    out = tmp_path / "acl.json5"
    proc = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--watcher", "ops", "--watcher", "dash",
                 "--by", by, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    head = _header(out.read_text())
    assert f"access control for the router (by {by}): coordinator = coordinator; A = A, B = B" in head
    assert "watchers (cosim watch: bcc/status and bcc/row only) = ops, dash" in head
    alone = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--by", by)
    assert alone.returncode == 0 and not any("watcher" in line for line in _header(alone.stdout))


# -- on a live router -----------------------------------------------------------------------------------
class Intruder:
    """A session with someone else's certificate that tries everything a reader or impostor would."""

    def __init__(self, locator: str, pki: PKI, cn: str) -> None:
        ident = pki[cn]
        tls = TlsFiles(str(pki.ca.ca), str(ident.cert), str(ident.key))
        self.cn = cn
        self.session = open_session(BusOptions(mode="client", connect=(locator,), extra=tls.pairs()))
        self.seen: list[str] = []
        self.asked: list[str] = []
        self._lock = threading.Lock()
        s = self.session
        remote = zenoh.Locality.REMOTE  # what other sessions send, not this one's own gets and puts
        self.entities = [
            s.declare_subscriber("**", self._saw, allowed_origin=remote),
            s.declare_subscriber(keys.sub_out(RUN, "A"), self._saw, allowed_origin=remote),
            s.liveliness().declare_subscriber("**", self._saw, history=True),
            # answer in A's place: the coordinator would count two replies and stop
            s.declare_queryable(keys.sub_key(RUN, "A", "step"), self._impersonate, allowed_origin=remote),
        ]

    def _saw(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.seen.append(str(sample.key_expr))

    def _impersonate(self, query: zenoh.Query) -> None:
        with self._lock:
            self.asked.append(str(query.key_expr))
        query.reply(query.key_expr, b"forged")
        query.drop()

    def replies(self, key: str) -> list[str]:
        """Keys of the replies a get collects (its own queryable takes remote queries only)."""
        payload = encode(DescribeRequest(run_id=RUN, subsystem="A"))
        got = self.session.get(key, payload=payload, timeout=2.0, consolidation=zenoh.ConsolidationMode.NONE,
                               target=zenoh.QueryTarget.ALL)
        return [str(r.ok.key_expr) for r in got if r.ok is not None]

    def close(self) -> None:
        for e in self.entities:
            e.undeclare()
        self.session.close()


def test_only_the_coordinator_reaches_a_supplier(procs: Processes, pki: PKI, tmp_path):
    acl = tmp_path / "acl.json5"
    proc = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--watcher", "ops", "--out", str(acl))
    assert proc.returncode == 0, proc.stderr
    locator = start_router(procs, "--config", str(acl), *pki.flags("router"))
    for name, target in (("A", "services/paper_a.py:SubsystemA"), ("B", "services/paper_b.py:SubsystemB")):
        procs.start(["serve", target, "--name", name, "--run", RUN, "--mode", "client", "--connect", locator,
                     *pki.flags(name)], name)
    ident = pki["coordinator"]
    bcc = TlsFiles(str(pki.ca.ca), str(ident.cert), str(ident.key))
    with open_session(BusOptions(mode="client", connect=(locator,), extra=bcc.pairs())) as s:
        assert wait_for_subsystems(s, RUN, ["A", "B"], 20) == {"A", "B"}
        # the control: the coordinator's identity gets A's description
        got = list(s.get(keys.sub_key(RUN, "A", "describe"), payload=encode(DescribeRequest(run_id=RUN, subsystem="A")),
                         timeout=5.0))
        assert len(got) == 1 and isinstance(decode(got[0].ok.payload.to_bytes()), DescribeReply)

    intruders = [Intruder(locator, pki, "B"), Intruder(locator, pki, "mallory")]
    try:
        for intruder in intruders:
            for key in (keys.sub_key(RUN, "A", "describe"), keys.sub_key(RUN, "A", "step"), f"cosim/{RUN}/**",
                        "cosim/**", "**"):
                assert intruder.replies(key) == [], (intruder.cn, key)
            assert [str(r.ok.key_expr) for r in intruder.session.liveliness().get("**", timeout=1.0)
                    if r.ok is not None] == []
            intruder.session.put(keys.ctl_stop(RUN), b"stop")  # not allowed: the services keep serving

        watch = subprocess.Popen([*COSIM, "watch", RUN, "--mode", "client", "--connect", locator, "--timeout", "60",
                                  *pki.flags("ops")], cwd=ROOT, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)
        procs.procs.append(watch)
        assert watch.stdout is not None and "waiting for status" in watch.stdout.readline()
        out = tmp_path / "out"
        proc = cosim("coordinate", "examples/paper/fig6a.toml", "--run", RUN, "--mode", "client", "--connect",
                     locator, *pki.flags("coordinator"), "--out", str(out), "--no-plots", "--stop-services",
                     "--set", "coordinator.zquery=exact", "--set", "run.t_end=3")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        text, _ = watch.communicate(timeout=30)
        assert "[completed] step 30/30" in text  # the watcher follows the run
        for p in procs.procs[1:3]:
            assert p.wait(10) == 0  # stopped by the coordinator at the end (not by the intruders before)
    finally:
        for intruder in intruders:
            intruder.close()
    for intruder in intruders:
        leaked = [k for k in intruder.seen if "/sub/A/" in k or "/bcc/" in k]
        assert leaked == [], (intruder.cn, leaked)
        assert intruder.asked == [], (intruder.cn, intruder.asked)
    run_memory(paper_system("fig6a", "coordinator.zquery=exact", "run.t_end=3"), tmp_path / "memory")
    np.testing.assert_array_equal(np.array(read_results(out / "results.csv")[1]),
                                  np.array(read_results(tmp_path / "memory" / "results.csv")[1]))


def _password_bus(tmp_path, supplier: str, section: dict) -> tuple[BusOptions, Any]:
    """A router with user/password authentication and ``section`` as its access control, and a function
    giving a client's options; the users are the coordinator, ``supplier`` and mallory."""
    users = tmp_path / "users.txt"
    users.write_text(f"coordinator:c-pass\n{supplier}:a-pass\nmallory:m-pass\n")
    locator = f"tcp/127.0.0.1:{free_port()}"
    router = BusOptions(mode="router", listen=(locator,), extra=(
        ("transport/auth/usrpwd/dictionary_file", str(users)), *((f"access_control/{k}", v) for k, v in
                                                                 section.items())))

    def client(user: str, password: str) -> BusOptions:
        return BusOptions(mode="client", connect=(locator,), extra=(("transport/auth/usrpwd/user", user),
                                                                    ("transport/auth/usrpwd/password", password)))

    return router, client


def test_user_names_as_identities(tmp_path):
    """Zenoh's user/password authentication instead of certificates: the same rules, matched by user name."""
    router, client = _password_bus(tmp_path, "A", access_control([RUN], ["A"], Identities(by="username")))

    request = encode(DescribeRequest(run_id=RUN, subsystem="A"))
    service = SubsystemService(load_class("services/paper_a.py:SubsystemA", ROOT), "A")
    with open_session(router), open_session(client("A", "a-pass")) as a, ServiceHost(a, service, RUN), \
            open_session(client("coordinator", "c-pass")) as bcc, open_session(client("mallory", "m-pass")) as m:
        assert wait_for_subsystems(bcc, RUN, ["A"], 10) == {"A"}
        assert len([r for r in bcc.get(keys.sub_key(RUN, "A", "describe"), payload=request, timeout=5.0)
                    if r.ok is not None]) == 1
        assert [r for r in m.get("cosim/**", payload=request, timeout=1.0) if r.ok is not None] == []
    with open_session(router), pytest.raises(TransportError, match="cannot open a Zenoh session"):
        open_session(client("A", "wrong"))


def test_a_supplier_serving_two_parts_under_one_identity_is_batched_and_private(tmp_path):
    """One user name for a process serving b1 and b2: the coordinator steps both in one batch query through
    the access control; another identity reaches neither the parts nor the batch key."""
    router, client = _password_bus(tmp_path, "acme", access_control(
        [RUN], ["b1", "b2"], Identities(suppliers={"b1": "acme", "b2": "acme"}, by="username")))

    lti = load_class("services/lti.py:LTI", ROOT)
    services = [SubsystemService(lti, n, batch="b1") for n in ("b1", "b2")]
    with open_session(router), open_session(client("acme", "a-pass")) as acme, \
            open_session(client("coordinator", "c-pass")) as bcc, open_session(client("mallory", "m-pass")) as m:
        hosts = [ServiceHost(acme, s, RUN) for s in services]
        with BatchHost(acme, hosts, RUN), hosts[0], hosts[1]:
            assert wait_for_subsystems(bcc, RUN, ["b1", "b2"], 10) == {"b1", "b2"}
            transport = ZenohTransport(bcc, RUN, ["b1", "b2"], timeout=5.0)
            for n in ("b1", "b2"):
                reply = decode(transport.exchange("describe", {n: encode(DescribeRequest(run_id=RUN, subsystem=n))})[n])
                assert isinstance(reply, DescribeReply) and reply.batch == "b1"
            transport.use_batches({"b1": "b1", "b2": "b1"})
            step = {n: encode(StepRequest(run_id=RUN, step=0, t=0.0, dt=0.1, inputs=[1.0])) for n in ("b1", "b2")}
            got = transport.exchange("step", step)
            assert transport.queries == 3 and all(isinstance(decode(got[n]), StepReply) for n in got)
            transport.close()
            batch = encode(BatchRequest(run_id=RUN, phase="step", requests=step))
            for key in (keys.sub_batch(RUN, "b1"), keys.sub_key(RUN, "b2", "describe"), "cosim/**"):
                assert [r for r in m.get(key, payload=batch, timeout=1.0) if r.ok is not None] == [], key

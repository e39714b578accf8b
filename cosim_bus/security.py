"""Security settings as data: TLS options for the Zenoh configuration and the router's access-control rules.

Pure code (no ``zenoh`` import): :class:`TlsFiles` turns ``--tls-ca``, ``--tls-cert`` and ``--tls-key`` into
(JSON5 path, value) pairs for :class:`~cosim_bus.transport.zenoh_bus.BusOptions`; :func:`access_control`
writes the router's ``access_control`` section for a system, so that each supplier's keys are reachable by
the coordinator's identity alone (``cosim acl``); :func:`open_failure_hint` says what to check when a
secured session is refused (Zenoh reports every refusal with the same generic error).

Identities are the common names (CN) of the mTLS client certificates, or user names of Zenoh's
user/password authentication: the coordinator has one, each supplier one (by default its subsystem name),
and optional watchers (``cosim watch``) one each.

The rules are an allow-list under ``default_permission: "deny"``; each identity may, on the keys of its run
(see :mod:`cosim_bus.protocol.keys`)::

    supplier N     declare its queryables, receive queries and send replies on sub/N/{describe,step,top,restore};
                   declare its token sub/N/alive; publish sub/N/out; receive ctl/stop
    coordinator    send queries to and receive replies from every sub/*/{describe,step,top,restore}; see the
                   sub/*/alive tokens; publish ctl/stop, bcc/status, bcc/row, declare bcc/alive;
                   subscribe to sub/*/out, bcc/status and bcc/row
    watcher        subscribe to bcc/status and bcc/row

Denying ``query`` alone would not stop a wildcard get from collecting replies, which is why nothing is
allowed that is not listed: replies (egress) reach only the coordinator, and queries only the supplier
they are addressed to.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from .protocol import keys

__all__ = ["TlsFiles", "Identities", "access_control", "render_json5", "open_failure_hint", "check_endpoints"]

_TLS = "transport/link/tls"


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of one process: the CA it trusts, and its own certificate and key.

    - ``ca`` alone: TLS to a router whose certificate this CA signed (server authentication only).
    - ``cert`` and ``key``: the certificate this process shows, as a router (listening) or as a client
      (connecting); with ``ca`` too, mutual TLS: a router then accepts only clients with a certificate signed
      by ``ca``, and a client offers its certificate.
    """

    ca: str | None = None
    cert: str | None = None
    key: str | None = None

    @property
    def enabled(self) -> bool:
        return bool(self.ca or self.cert or self.key)

    @property
    def mutual(self) -> bool:
        return bool(self.ca and self.cert and self.key)

    def problems(self) -> list[str]:
        """What is wrong with the flags: a certificate without its key, a file that cannot be read."""
        out = []
        if bool(self.cert) != bool(self.key):
            given, missing = ("--tls-cert", "--tls-key") if self.cert else ("--tls-key", "--tls-cert")
            out.append(f"{given} is given without {missing}: give both, the certificate and its private key")
        for flag, value in (("--tls-ca", self.ca), ("--tls-cert", self.cert), ("--tls-key", self.key)):
            if value:
                path = Path(value)
                if not path.is_file():
                    out.append(f"{flag}: file {value} does not exist")
                elif not _readable(path):
                    out.append(f"{flag}: file {value} cannot be read")
                elif b"-----BEGIN" not in path.read_bytes()[:4096]:
                    out.append(f"{flag}: {value} is not a PEM file (no '-----BEGIN' line)")
        return out

    def pairs(self) -> tuple[tuple[str, Any], ...]:
        """(JSON5 path, value) pairs for ``BusOptions.extra``; empty when no file is given.

        The same certificate serves both directions (listening and connecting), so a router, a peer and a
        client take the same flags. Paths are made absolute: Zenoh resolves them against its own working
        directory.
        """
        out: list[tuple[str, Any]] = []
        if self.ca:
            out.append((f"{_TLS}/root_ca_certificate", _abs(self.ca)))
        if self.cert and self.key:
            for side in ("listen", "connect"):
                out.append((f"{_TLS}/{side}_certificate", _abs(self.cert)))
                out.append((f"{_TLS}/{side}_private_key", _abs(self.key)))
        if self.enabled:
            out.append((f"{_TLS}/enable_mtls", self.mutual))
        return tuple(out)


def _abs(path: str) -> str:
    return str(Path(path).expanduser().resolve())


def _readable(path: Path) -> bool:
    try:
        with path.open("rb"):
            return True
    except OSError:
        return False


def check_endpoints(endpoints: Iterable[str], flag: str, tls: TlsFiles, listening: bool) -> list[str]:
    """Problems with ``--connect``/``--listen`` locators, alone and together with the TLS flags."""
    out = []
    for ep in endpoints:
        proto, sep, addr = ep.partition("/")
        if not sep or not proto or not addr or ":" not in addr:
            out.append(f"{flag} {ep!r}: expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447 or tls/localhost:7447")
            continue
        if tls.enabled and proto != "tls":
            out.append(f"{flag} {ep}: TLS flags are given but this endpoint is {proto}/, which would not use "
                       f"them; write tls/{addr}")
        if proto == "tls" and listening and not (tls.cert and tls.key):
            out.append(f"{flag} {ep}: listening on tls/ needs --tls-cert and --tls-key (the certificate "
                       "clients will check)")
    return out


def open_failure_hint(tls: TlsFiles, endpoints: Sequence[str], mode: str | None) -> str:
    """What to check when a session could not be opened, for the security settings in use.

    Zenoh refuses a wrong CA, a missing client certificate, a plaintext client on a TLS port and a wrong
    password alike, with one generic error at open: this names each possible cause.
    """
    tls_eps = [e for e in endpoints if e.startswith("tls/")]
    if not tls_eps:
        return ("If the router uses TLS, connect to tls/HOST:PORT and give --tls-ca (and --tls-cert/--tls-key "
                "if it requires mutual TLS): a plaintext client is refused with this same error.")
    checks = []
    if not tls.ca:
        checks.append("no --tls-ca is given: the router's certificate cannot be verified; give the CA that "
                      "signed it")
    else:
        checks.append(f"--tls-ca {tls.ca} must be the CA that signed the router's certificate")
    hosts = sorted({e.split("/", 1)[1].rsplit(":", 1)[0] for e in tls_eps})
    checks.append(f"the router's certificate must name {', '.join(hosts)} (a DNS or IP subject "
                  "alternative name), and be valid today")
    if not (tls.cert and tls.key):
        checks.append("if the router requires mutual TLS, give --tls-cert and --tls-key signed by a CA it trusts")
    else:
        checks.append(f"--tls-cert {tls.cert} must be signed by a CA the router trusts (its --tls-ca)")
    checks.append("the router must listen on tls/ (a tcp/ port refuses TLS)")
    return "With TLS, check: " + "; ".join(checks) + "."


# -- access control -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Identities:
    """Who is who on the bus.

    Parameters
    ----------
    coordinator
        The coordinator's certificate common name (or user name).
    suppliers
        Subsystem name -> identity; a subsystem not listed is identified by its own name.
    watchers
        Identities allowed to follow the run's status and rows (``cosim watch``).
    by
        ``"cert"``: mTLS certificate common names; ``"username"``: user/password authentication;
        ``"both"``: a client must match both (its certificate and its user name).
    """

    coordinator: str = "coordinator"
    suppliers: Mapping[str, str] | None = None
    watchers: tuple[str, ...] = ()
    by: Literal["cert", "username", "both"] = "cert"

    def supplier(self, name: str) -> str:
        return (self.suppliers or {}).get(name, name)


def _rule(rule_id: str, flow: str, messages: Sequence[str], key_exprs: Sequence[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": list(messages),
            "key_exprs": sorted(set(key_exprs))}


def _subject(subject_id: str, identity: str, by: str) -> dict[str, Any]:
    out: dict[str, Any] = {"id": subject_id}
    if by in ("cert", "both"):
        out["cert_common_names"] = [identity]
    if by in ("username", "both"):
        out["usernames"] = [identity]
    return out


def access_control(runs: Sequence[str], subsystems: Sequence[str], ids: Identities) -> dict[str, Any]:
    """The router's ``access_control`` section (a dict, for :func:`render_json5`) for ``subsystems``.

    Subsystems may share an identity: one supplier serving several parts from one process (``cosim serve
    --name b1 --name b2 ...``) holds one certificate, and gets the rules of all of them.

    Raises
    ------
    ValueError
        If a run id or subsystem name is not a valid key segment, a list is empty, or the coordinator, a
        supplier or a watcher share an identity (the rules could then not tell them apart).
    """
    if not runs or not subsystems:
        raise ValueError("give at least one run and one subsystem")
    for run in runs:
        keys.check_segment(run, "run id")
    for name in subsystems:
        keys.check_segment(name, "subsystem name")
    # each supplier's identity with the subsystems it serves, in the order of the system
    served: dict[str, list[str]] = {}
    for name in subsystems:
        served.setdefault(ids.supplier(name), []).append(name)
    parties = [("the coordinator", ids.coordinator)] + [
        (f"subsystem{'s' if len(ns) > 1 else ''} {', '.join(ns)}", identity) for identity, ns in served.items()]
    seen: dict[str, str] = {}
    for who, identity in parties:
        if not identity:
            raise ValueError(f"{who} has an empty identity")
        if identity in seen:
            raise ValueError(f"{who} and {seen[identity]} share the identity {identity!r}: give each its own "
                             "certificate common name (or user name)")
        seen[identity] = who
    for w in ids.watchers:
        if w in seen and w != ids.coordinator:
            raise ValueError(f"watcher {w!r} is also the identity of {seen[w]}")

    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def queryables(name: str) -> list[str]:
        return [keys.sub_key(run, name, phase) for run in runs for phase in keys.PHASES] + \
            [keys.sub_batch(run, name) for run in runs]

    stops = [keys.ctl_stop(run) for run in runs]
    for identity, names in served.items():
        sid = f"supplier-{names[0]}"
        own = [k for name in names for k in queryables(name)]
        outs_of = [keys.sub_out(run, name) for run in runs for name in names]
        mine = [
            _rule(f"{sid}-declare", "ingress", ["declare_queryable", "reply"], own),
            _rule(f"{sid}-queries", "egress", ["query"], own),
            _rule(f"{sid}-token", "ingress", ["liveliness_token"],
                  [keys.sub_alive(run, name) for run in runs for name in names]),
            _rule(f"{sid}-out", "ingress", ["put"], outs_of),
            # who subscribes to its outputs: without it a publisher may drop its samples at the source
            _rule(f"{sid}-out-subs", "egress", ["declare_subscriber"], outs_of),
            _rule(f"{sid}-stop-sub", "ingress", ["declare_subscriber"], stops),
            _rule(f"{sid}-stop", "egress", ["put"], stops),
        ]
        rules += mine
        subjects.append(_subject(sid, identity, ids.by))
        # by id, not by prefix: subsystem "A" must not get the rules of a subsystem "A-2"
        policies.append({"id": sid, "subjects": [sid], "rules": [r["id"] for r in mine]})

    every = [k for name in subsystems for k in queryables(name)]
    alive = [keys.sub_alive_all(run) for run in runs]
    tokens = [keys.sub_alive(run, name) for run in runs for name in subsystems]
    outs = [keys.sub_out(run, name) for run in runs for name in subsystems]
    status = [keys.bcc_key(run, what) for run in runs for what in ("status", "row")]
    cid = "coordinator"
    rules += [
        _rule(f"{cid}-query", "ingress", ["query"], every),
        _rule(f"{cid}-replies", "egress", ["reply"], every),
        # where the queryables and the subscribers are: a client sends nothing where it knows of none
        _rule(f"{cid}-queryables", "egress", ["declare_queryable"], every),
        _rule(f"{cid}-subscribers", "egress", ["declare_subscriber"], stops + status),
        # seeing who is there: the liveliness subscriber (its history comes as a liveliness query)
        _rule(f"{cid}-alive-sub", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], alive),
        _rule(f"{cid}-alive", "egress", ["liveliness_token", "reply"], alive + tokens),
        _rule(f"{cid}-publish", "ingress", ["put"], stops + status),
        _rule(f"{cid}-token", "ingress", ["liveliness_token"], [keys.bcc_key(run, "alive") for run in runs]),
        _rule(f"{cid}-follow-sub", "ingress", ["declare_subscriber"], outs + status),
        _rule(f"{cid}-follow", "egress", ["put"], outs + status),
    ]
    subjects.append(_subject(cid, ids.coordinator, ids.by))
    policies.append({"id": cid, "subjects": [cid], "rules": [r["id"] for r in rules if r["id"].startswith(cid + "-")]})

    watchers = [w for w in dict.fromkeys(ids.watchers) if w != ids.coordinator]
    if watchers:
        rules += [_rule("watcher-sub", "ingress", ["declare_subscriber"], status),
                  _rule("watcher-status", "egress", ["put"], status)]
        for i, w in enumerate(watchers):
            subjects.append(_subject(f"watcher-{i + 1}", w, ids.by))
        policies.append({"id": "watchers", "subjects": [f"watcher-{i + 1}" for i in range(len(watchers))],
                         "rules": ["watcher-sub", "watcher-status"]})
    ids_seen = [r["id"] for r in rules]
    clash = sorted({i for i in ids_seen if ids_seen.count(i) > 1})
    if clash:
        raise ValueError(f"subsystem names give the same rule id twice ({', '.join(clash)}): rename one of them")
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def render_json5(section: Mapping[str, Any], comment: str = "") -> str:
    """A Zenoh JSON5 configuration file holding ``access_control`` (JSON is valid JSON5)."""
    head = "".join(f"// {line}\n" for line in comment.splitlines())
    return head + json.dumps({"access_control": section}, indent=2) + "\n"

"""Security settings as data: TLS options for the Zenoh configuration and the router's access-control rules.

Pure code (no ``zenoh`` import): :class:`TlsFiles` turns ``--tls-ca``, ``--tls-cert`` and ``--tls-key`` into
(JSON5 path, value) pairs for :class:`~cosim_bus.transport.zenoh_bus.BusOptions`; :func:`access_control`
writes the router's ``access_control`` section for a system, so that each supplier's keys are reachable by
the coordinator's identity alone (``cosim acl``); :func:`open_failure_hint` says what to check when a
secured session is refused (Zenoh reports every refusal with the same generic error).

Identities are the common names (CN) of the mTLS client certificates, or user names of Zenoh's
user/password authentication: the coordinator has one, each supplier one (by default its subsystem name),
and optional watchers (``cosim watch``) one each. A certificate identity is 1 to 64 letters, digits, '.',
'_' and '-' (:func:`check_identity`), and a certificate must name exactly one: Zenoh takes the *first* CN
of a subject as the identity, so ``/CN=coordinator/CN=mallory`` would pass as the coordinator.
:func:`check_certificate` refuses such a ``--tls-cert`` before anything starts (``TlsFiles.problems``).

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

import base64
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from .protocol import keys

__all__ = ["TlsFiles", "Identities", "access_control", "render_json5", "open_failure_hint", "check_endpoints",
           "check_identity", "check_certificate", "certificate_common_names"]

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
                elif flag == "--tls-cert":
                    out += check_certificate(value, flag)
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


# -- certificate identities -------------------------------------------------------------------------------
_IDENTITY = re.compile(r"[A-Za-z0-9._-]{1,64}")
_IDENTITY_RULE = "may hold only letters, digits, '.', '_' and '-' (1 to 64)"


def check_identity(value: str, what: str = "identity") -> str:
    """A certificate identity: 1 to 64 ASCII letters, digits, '.', '_' and '-' (every subsystem name is one).

    No spaces, no other characters (no look-alike letters of other scripts), nothing that openssl's
    ``-subj /CN=...`` would read as a second attribute ('/', '+', '=', '\\').

    Raises
    ------
    ValueError
        If it is not.
    """
    if not isinstance(value, str) or not _IDENTITY.fullmatch(value):
        raise ValueError(f"{what} {value!r} {_IDENTITY_RULE}")
    return value


_CN_OID = b"\x55\x04\x03"  # 2.5.4.3, id-at-commonName
# DER string types an attribute value may have, and how to decode them
_STRINGS = {0x0C: "utf-8", 0x13: "ascii", 0x16: "ascii", 0x1A: "ascii", 0x14: "latin-1", 0x1E: "utf-16-be",
            0x1C: "utf-32-be"}
_PEM_CERT = re.compile(rb"-----BEGIN CERTIFICATE-----(.*?)-----END CERTIFICATE-----", re.S)


def _tlv(der: bytes, pos: int, end: int) -> tuple[int, int, int]:
    """(tag, start, end) of the value of the DER element at ``pos``, which must end by ``end``."""
    if pos + 2 > end:
        raise ValueError("truncated")
    tag, n = der[pos], der[pos + 1]
    pos += 2
    if tag & 0x1F == 0x1F:
        raise ValueError("unexpected high tag number")
    if n & 0x80:
        k = n & 0x7F
        if not 1 <= k <= 4 or pos + k > end:
            raise ValueError("bad length")
        n = int.from_bytes(der[pos:pos + k], "big")
        pos += k
    if pos + n > end:
        raise ValueError("truncated")
    return tag, pos, pos + n


def _children(der: bytes, start: int, end: int) -> list[tuple[int, int, int]]:
    out, pos = [], start
    while pos < end:
        item = _tlv(der, pos, end)
        out.append(item)
        pos = item[2]
    return out


def _der_common_names(der: bytes) -> list[str | None]:
    """The CN values of a DER certificate's subject, in order (None for one that is not readable text)."""
    tag, start, end = _tlv(der, 0, len(der))
    if tag != 0x30:
        raise ValueError("not a SEQUENCE")
    tag, start, end = _tlv(der, start, end)  # tbsCertificate
    if tag != 0x30:
        raise ValueError("no tbsCertificate")
    fields = _children(der, start, end)
    if fields and fields[0][0] == 0xA0:  # [0] version
        fields = fields[1:]
    # serialNumber, signature, issuer, validity, subject
    if len(fields) < 5 or [f[0] for f in fields[:5]] != [0x02, 0x30, 0x30, 0x30, 0x30]:
        raise ValueError("unexpected tbsCertificate layout")
    _, start, end = fields[4]
    names: list[str | None] = []
    for rdn_tag, rs, re_ in _children(der, start, end):  # RelativeDistinguishedName: SET OF
        if rdn_tag != 0x31:
            raise ValueError("subject: RDN is not a SET")
        for atv_tag, a_s, a_e in _children(der, rs, re_):  # AttributeTypeAndValue: SEQUENCE
            parts = _children(der, a_s, a_e) if atv_tag == 0x30 else []
            if len(parts) != 2 or parts[0][0] != 0x06:
                raise ValueError("subject: bad attribute")
            (_, os_, oe), (vtag, vs, ve) = parts
            if der[os_:oe] != _CN_OID:
                continue
            codec = _STRINGS.get(vtag)
            try:
                names.append(der[vs:ve].decode(codec) if codec else None)
            except UnicodeDecodeError:
                names.append(None)
    return names


def certificate_common_names(path: str | Path) -> list[str | None]:
    """The common names (CN) in the subject of the first certificate of PEM file ``path``, in order.

    Read with a small DER reader (standard library only): the subject is the sixth field of the
    certificate's tbsCertificate, a sequence of sets of (OID, string) pairs. An entry is None where the value
    is not a string type or not valid in its encoding.

    Raises
    ------
    OSError
        If the file cannot be read.
    ValueError
        If it holds no PEM certificate, or the certificate cannot be parsed.
    """
    data = Path(path).read_bytes()
    m = _PEM_CERT.search(data)
    if not m:
        raise ValueError("it holds no certificate (no '-----BEGIN CERTIFICATE-----' block)")
    try:
        der = base64.b64decode(b"".join(m.group(1).split()), validate=True)
    except ValueError:
        raise ValueError("its certificate block is not valid base64") from None
    try:
        return _der_common_names(der)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"its certificate cannot be parsed ({exc})") from None


def check_certificate(path: str | Path, flag: str = "--tls-cert") -> list[str]:
    """Problems with the certificate a process shows (its identity), each naming ``flag`` and the file.

    The file must be a readable PEM certificate whose subject holds exactly one common name, and that name
    must be a valid identity (:func:`check_identity`). Zenoh takes the first CN of a subject as the identity
    access control matches, so a certificate with two would be taken for whoever the first names.
    """
    where = f"{flag}: {path}"
    try:
        names = certificate_common_names(path)
    except OSError as exc:
        return [f"{where} cannot be read ({exc.strerror or exc})"]
    except ValueError as exc:
        return [f"{where}: {exc}"]
    fix = "have the run's CA issue it with the subject /CN=IDENTITY alone (docs/security.md, Certificates)"
    if not names:
        return [f"{where}: the certificate's subject has no common name (CN), which is the identity access "
                f"control checks; {fix}"]
    if len(names) > 1:
        shown = ", ".join("CN=?" if n is None else f"CN={n}" for n in names)
        first = "an unreadable name" if names[0] is None else repr(names[0])
        return [f"{where}: the certificate's subject has {len(names)} common names ({shown}) where an identity "
                f"needs exactly one: Zenoh would take it for the first, {first}; {fix}"]
    (name,) = names
    if name is None:
        return [f"{where}: the certificate's common name is not readable text; {fix}"]
    if not _IDENTITY.fullmatch(name):
        return [f"{where}: the certificate's common name {name!r} is not a valid identity: an identity "
                f"{_IDENTITY_RULE}; {fix}"]
    return []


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
    for who, identity in parties + [("a watcher", w) for w in ids.watchers]:
        if not identity:
            raise ValueError(f"{who} has an empty identity")
        if ids.by != "username":  # no certificate that cosim accepts could carry it
            check_identity(identity, f"the identity of {who}")
    for who, identity in parties:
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
    """A Zenoh JSON5 configuration file holding ``access_control`` (JSON is valid JSON5), headed by ``comment``
    and, when the rules admit watchers, a line naming them (``cosim acl --watcher``)."""
    lines = comment.splitlines()
    watchers = _watchers(section)
    if watchers:
        lines.append(f"watchers (cosim watch: bcc/status and bcc/row only) = {', '.join(watchers)}")
    head = "".join(f"// {line}\n" for line in lines)
    return head + json.dumps({"access_control": section}, indent=2) + "\n"


def _watchers(section: Mapping[str, Any]) -> list[str]:
    """The identities of the watchers an ``access_control`` section of :func:`access_control` admits."""
    policy = next((p for p in section.get("policies", []) if p.get("id") == "watchers"), None)
    if policy is None:
        return []
    found: list[str] = []
    for subject in section.get("subjects", []):
        if subject.get("id") in policy.get("subjects", []):
            found += map(str, subject.get("cert_common_names") or subject.get("usernames") or [])
    return list(dict.fromkeys(found))

"""Certificate identities: a ``--tls-cert`` must name exactly one common name, and a valid identity.

Zenoh takes the *first* CN of a client certificate's subject as the identity its access control matches,
so a certificate for ``/CN=coordinator/CN=mallory`` signed by the run's CA is the coordinator to the
router. Certificates the tests sign (with any subject, as a CA that keeps a request's subject would):

    /CN=coordinator, /CN=A, /CN=supplier-a.example    no problem
    /CN=coordinator/CN=mallory (two RDNs)             2 common names: Zenoh would take it for 'coordinator'
    /CN=coordinator+CN=mallory (one RDN)              the same
    /CN=a b, /CN= (empty), a Cyrillic c, 65 chars     not a valid identity
    /O=acme (no CN)                                   no common name
    a key, a request, bad base64, cut DER             not a certificate

Through the real CLI, ``cosim router``, ``serve``, ``coordinate`` and ``watch`` refuse such a certificate
with exit code 2 and a message naming the file, before opening a session. On a live router the same
two-CN certificate, used by a client that is not cosim, does get the coordinator's rights: the check at
start protects the parties that run cosim, and the CA's signing recipe (docs/security.md) is what keeps
such certificates from existing.
"""

from __future__ import annotations

import base64
import warnings
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.name import _ASN1Type
from cryptography.x509.oid import NameOID

from cosim_bus.protocol import DescribeReply, DescribeRequest, decode, encode, keys
from cosim_bus.security import (
    Identities,
    TlsFiles,
    access_control,
    certificate_common_names,
    check_certificate,
    check_identity,
)

from ..bus.conftest import Processes, cosim, free_port
from .certs import Authority
from .conftest import PKI, start_router

RUN = "ident"
A = "services/paper_a.py:SubsystemA"
CN = NameOID.COMMON_NAME


def _cn(value: str, kind: _ASN1Type | None = None) -> x509.NameAttribute:
    with warnings.catch_warnings():  # empty and over-long names too: cryptography only warns about them
        warnings.simplefilter("ignore", UserWarning)
        return x509.NameAttribute(CN, value, kind, _validate=False)


def _sign(ca: Authority, stem: str, subject: x509.Name) -> tuple[Path, Path]:
    """A client/server certificate with ``subject`` exactly, signed by ``ca`` (valid for localhost), and its key."""
    got = ca.issue(stem, subject=subject, stem=stem)
    return got.cert, got.key


def _mallory(pki: PKI) -> tuple[Path, Path]:
    return _sign(pki.ca, "mallory", x509.Name([_cn("coordinator"), _cn("mallory")]))


# -- the check ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cn", ["coordinator", "A", "b1", "supplier-a.example", "ops", "router", "_x-1"])
def test_a_certificate_with_one_valid_common_name_passes(pki: PKI, cn):
    ident = pki[cn]
    assert certificate_common_names(ident.cert) == [cn]
    assert check_certificate(ident.cert) == []
    assert TlsFiles(str(pki.ca.ca), str(ident.cert), str(ident.key)).problems() == []


def test_string_types_and_other_attributes_are_read(pki: PKI):
    """BMPString and PrintableString names decode; other attributes (O, OU) are not common names."""
    org = x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Acme, Inc.")
    for stem, subject in (("bmp", x509.Name([org, _cn("A", _ASN1Type.BMPString)])),
                          ("printable", x509.Name([_cn("A", _ASN1Type.PrintableString), org]))):
        cert, _ = _sign(pki.ca, stem, subject)
        assert certificate_common_names(cert) == ["A"]
        assert check_certificate(cert) == []
    assert certificate_common_names(pki.ca.ca) == ["ca"]  # a CA certificate reads too


@pytest.mark.parametrize(("stem", "subject", "expected"), [
    ("two-rdns", [_cn("coordinator"), _cn("mallory")],
     "the certificate's subject has 2 common names (CN=coordinator, CN=mallory) where an identity needs exactly "
     "one: Zenoh would take it for the first, 'coordinator'"),
    ("one-rdn", [x509.RelativeDistinguishedName([_cn("coordinator"), _cn("mallory")])],
     "the certificate's subject has 2 common names"),
    ("three", [_cn("A"), x509.NameAttribute(NameOID.ORGANIZATION_NAME, "x"), _cn("B"), _cn("a b")],
     "has 3 common names (CN=A, CN=B, CN=a b)"),
    ("space", [_cn("a b")], "the certificate's common name 'a b' is not a valid identity: an identity may hold "
     "only letters, digits, '.', '_' and '-' (1 to 64)"),
    ("empty", [_cn("")], "the certificate's common name '' is not a valid identity"),
    ("cyrillic", [_cn("\u0441oordinator")], "the certificate's common name '\u0441oordinator' is not a valid identity"),
    ("newline", [_cn("coordinator\n")], "common name 'coordinator\\n' is not a valid identity"),
    ("long", [_cn("x" * 65)], "is not a valid identity"),
    ("slash", [_cn("coordinator/CN=mallory")], "is not a valid identity"),
    ("no-cn", [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "acme")],
     "the certificate's subject has no common name (CN)"),
])
def test_a_certificate_without_exactly_one_valid_common_name_is_refused(pki: PKI, stem, subject, expected):
    cert, key = _sign(pki.ca, stem, x509.Name(subject))
    problems = check_certificate(cert)
    assert len(problems) == 1, problems
    assert problems[0].startswith(f"--tls-cert: {cert}: "), problems
    assert expected in problems[0], problems
    assert "have the run's CA issue it with the subject /CN=IDENTITY alone" in problems[0]
    assert problems == [p for p in TlsFiles(str(pki.ca.ca), str(cert), str(key)).problems() if str(cert) in p]


def test_a_file_that_is_not_a_certificate_is_refused(pki: PKI, tmp_path):
    ident = pki["A"]
    csr = x509.CertificateSigningRequestBuilder().subject_name(x509.Name([_cn("A")])).sign(
        ec.generate_private_key(ec.SECP256R1()), hashes.SHA256())
    request = tmp_path / "A.csr"
    request.write_bytes(csr.public_bytes(serialization.Encoding.PEM))
    body = ident.cert.read_text().splitlines()
    bad_base64 = tmp_path / "bad64.pem"
    bad_base64.write_text("\n".join([body[0], "!!" + body[1][2:], *body[2:]]) + "\n")
    der = base64.b64decode("".join(body[1:-1]))
    cut = tmp_path / "cut.pem"
    cut.write_text("-----BEGIN CERTIFICATE-----\n" + base64.b64encode(der[:200]).decode() + "\n"
                   "-----END CERTIFICATE-----\n")
    junk = tmp_path / "junk.pem"
    junk.write_text("-----BEGIN CERTIFICATE-----\n" + base64.b64encode(b"\x04\x03abc").decode() + "\n"
                    "-----END CERTIFICATE-----\n")
    for path, expected in ((ident.key, "it holds no certificate (no '-----BEGIN CERTIFICATE-----' block)"),
                           (request, "it holds no certificate"),
                           (bad_base64, "its certificate block is not valid base64"),
                           (cut, "its certificate cannot be parsed (truncated)"),
                           (junk, "its certificate cannot be parsed (not a SEQUENCE)"),
                           (tmp_path / "missing.pem", "cannot be read")):
        problems = check_certificate(path, "--tls-cert")
        assert len(problems) == 1 and problems[0].startswith(f"--tls-cert: {path}") and expected in problems[0], \
            (path, problems)
    # a chain: the first certificate is the one the process shows
    chain = tmp_path / "chain.pem"
    mallory, _ = _mallory(pki)
    chain.write_bytes(ident.cert.read_bytes() + mallory.read_bytes())
    assert check_certificate(chain) == []
    chain.write_bytes(mallory.read_bytes() + ident.cert.read_bytes())
    assert "2 common names" in check_certificate(chain)[0]


def test_identities():
    for good in ("coordinator", "A", "A-2", "b_1", "supplier-a.example", "x" * 64):
        assert check_identity(good) == good
    for bad in ("", "a b", "A\n", "x" * 65, "coordinator/CN=mallory", "A+CN=B", "\u0441oordinator", "a,b"):
        with pytest.raises(ValueError, match="may hold only letters, digits"):
            check_identity(bad)


def test_acl_identities_are_certificate_identities():
    """``cosim acl`` writes rules only for identities a certificate cosim accepts can carry (by cert or both);
    user names are Zenoh's business."""
    for ids in (Identities(coordinator="co ordinator"), Identities(suppliers={"A": "a/b"}),
                Identities(watchers=("ops", "o p")), Identities(coordinator="c\n", by="both")):
        with pytest.raises(ValueError, match="may hold only letters, digits"):
            access_control([RUN], ["A"], ids)
    section = access_control([RUN], ["A"], Identities(coordinator="bcc.example.com", watchers=("ops",)))
    assert {s["id"]: s["cert_common_names"] for s in section["subjects"]}["coordinator"] == ["bcc.example.com"]
    users = access_control([RUN], ["A"], Identities(coordinator="co ordinator", by="username"))
    assert {s["id"]: s["usernames"] for s in users["subjects"]}["coordinator"] == ["co ordinator"]


# -- through the CLI ------------------------------------------------------------------------------------
def _command(command: str, locator: str, out: Path) -> list[str]:
    return {
        "router": ["router", "--listen", locator],
        "serve": ["serve", A, "--name", "A", "--run", RUN, "--mode", "client", "--connect", locator],
        "coordinate": ["coordinate", "examples/paper/fig6a.toml", "--run", RUN, "--mode", "client", "--connect",
                       locator, "--no-plots", "--out", str(out)],
        "watch": ["watch", RUN, "--mode", "client", "--connect", locator],
    }[command]


@pytest.mark.parametrize(("command", "kind"), [("router", "two"), ("serve", "two"), ("serve", "space"),
                                               ("coordinate", "two"), ("watch", "two")])
def test_the_cli_refuses_the_certificate_before_opening_a_session(pki: PKI, tmp_path, command, kind):
    subject = [_cn("coordinator"), _cn("mallory")] if kind == "two" else [_cn("a b")]
    cert, key = _sign(pki.ca, f"bad-{kind}", x509.Name(subject))
    # nothing listens there: had a session been opened, a client would fail to open it (exit 1) and a
    # router would keep running until the timeout
    locator = f"tls/127.0.0.1:{free_port()}"
    proc = cosim(*_command(command, locator, tmp_path / "out"), "--tls-ca", str(pki.ca.ca), "--tls-cert", str(cert),
                 "--tls-key", str(key), timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.startswith("cosim: configuration error: "), proc.stderr
    assert f"--tls-cert: {cert}: " in proc.stderr
    if kind == "two":
        assert "has 2 common names (CN=coordinator, CN=mallory)" in proc.stderr
        assert "Zenoh would take it for the first, 'coordinator'" in proc.stderr
    else:
        assert "common name 'a b' is not a valid identity" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_a_two_cn_certificate_is_the_coordinator_to_a_router(procs: Processes, pki: PKI, tmp_path):
    """Why the CA must never sign one: a client that is not cosim, holding /CN=coordinator/CN=mallory,
    gets the coordinator's rights (here: A's description) from a router with ``cosim acl`` rules, while
    /CN=mallory alone gets nothing; cosim itself refuses to start with that certificate."""
    from cosim_bus.transport.zenoh_bus import BusOptions, open_session, wait_for_subsystems

    acl = tmp_path / "acl.json5"
    proc = cosim("acl", "examples/paper/fig6a.toml", "--run", RUN, "--out", str(acl))
    assert proc.returncode == 0, proc.stderr
    locator = start_router(procs, "--config", str(acl), *pki.flags("router"))
    procs.start(["serve", A, "--name", "A", "--run", RUN, "--mode", "client", "--connect", locator,
                 *pki.flags("A")], "A")
    request = encode(DescribeRequest(run_id=RUN, subsystem="A"))

    def describe(cert: Path, key: Path) -> list[object]:
        tls = TlsFiles(str(pki.ca.ca), str(cert), str(key))
        with open_session(BusOptions(mode="client", connect=(locator,), extra=tls.pairs())) as s:
            got = s.get(keys.sub_key(RUN, "A", "describe"), payload=request, timeout=5.0)
            return [decode(r.ok.payload.to_bytes()) for r in got if r.ok is not None]

    coordinator = pki["coordinator"]
    tls = TlsFiles(str(pki.ca.ca), str(coordinator.cert), str(coordinator.key))
    with open_session(BusOptions(mode="client", connect=(locator,), extra=tls.pairs())) as s:
        assert wait_for_subsystems(s, RUN, ["A"], 20) == {"A"}
    stranger = pki["mallory"]
    assert describe(stranger.cert, stranger.key) == []
    cert, key = _mallory(pki)
    got = describe(cert, key)
    assert len(got) == 1 and isinstance(got[0], DescribeReply), got
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--run", RUN, "--mode", "client", "--connect", locator,
                 "--tls-ca", str(pki.ca.ca), "--tls-cert", str(cert), "--tls-key", str(key), "--no-plots",
                 "--out", str(tmp_path / "out"), timeout=60)
    assert proc.returncode == 2 and "has 2 common names" in proc.stderr, proc.stderr

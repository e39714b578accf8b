"""TLS and mutual TLS between all processes, with certificates the test makes (CA, localhost/127.0.0.1).

    cosim router --config router.json5 (mTLS) ── tls/127.0.0.1:PORT ──┬── cosim serve ... --name A  --tls-*
                                                                      ├── cosim serve ... --name B  --tls-*
                                                                      ├── cosim coordinate ...      --tls-*
                                                                      └── cosim watch RUN           --tls-*

A plaintext client, a client that trusts another CA and a client without a certificate are refused at
open, and the error says what to check.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cosim_bus.cli import main
from cosim_bus.errors import TransportError
from cosim_bus.runtime.local import run_memory
from cosim_bus.runtime.results import read_results
from cosim_bus.security import TlsFiles
from cosim_bus.transport.zenoh_bus import BusOptions, open_session

from ..bus.conftest import COSIM, ROOT, Processes, cosim, free_port, wait_port
from ..conftest import paper_system
from .certs import Authority
from .conftest import PKI

A = "services/paper_a.py:SubsystemA"
B = "services/paper_b.py:SubsystemB"


def _router_config(path: Path, pki: PKI, locator: str) -> Path:
    ident = pki["router"]
    conf = {"mode": "router", "listen": {"endpoints": [locator]}, "scouting": {"multicast": {"enabled": False}},
            "transport": {"link": {"tls": {"listen_certificate": str(ident.cert),
                                           "listen_private_key": str(ident.key),
                                           "root_ca_certificate": str(pki.ca.ca), "enable_mtls": True}}}}
    path.write_text(json.dumps(conf))
    return path


def test_a_run_over_mutual_tls(procs: Processes, pki: PKI, tmp_path):
    port = free_port()
    locator = f"tls/127.0.0.1:{port}"
    procs.start(["router", "--config", str(_router_config(tmp_path / "router.json5", pki, locator))], "router")
    wait_port(port)
    for name, target in (("A", A), ("B", B)):
        procs.start(["serve", target, "--name", name, "--run", "tls", "--mode", "client", "--connect", locator,
                     *pki.flags(name)], name)
    watch = subprocess.Popen([*COSIM, "watch", "tls", "--mode", "client", "--connect", locator, "--timeout", "60",
                              *pki.flags("watcher")], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    procs.procs.append(watch)
    assert watch.stdout is not None and "waiting for status" in watch.stdout.readline()
    out = tmp_path / "out"
    proc = cosim("coordinate", "examples/paper/fig6a.toml", "--run", "tls", "--mode", "client", "--connect",
                 locator, *pki.flags("coordinator"), "--out", str(out), "--no-plots", "--stop-services",
                 "--set", "coordinator.zquery=exact", "--set", "run.t_end=3")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"connect {locator}" in proc.stdout and "found subsystem A" in proc.stdout
    text, _ = watch.communicate(timeout=30)
    assert "[completed] step 30/30" in text
    run_memory(paper_system("fig6a", "coordinator.zquery=exact", "run.t_end=3"), tmp_path / "memory")
    np.testing.assert_array_equal(np.array(read_results(out / "results.csv")[1]),
                                  np.array(read_results(tmp_path / "memory" / "results.csv")[1]))
    for p in procs.procs[1:3]:
        assert p.wait(10) == 0


@pytest.fixture
def mtls_router(pki: PKI):
    """An in-process router requiring mutual TLS; its locator."""
    locator = f"tls/127.0.0.1:{free_port()}"
    ident = pki["router"]
    tls = TlsFiles(str(pki.ca.ca), str(ident.cert), str(ident.key))
    with open_session(BusOptions(mode="router", listen=(locator,), extra=tls.pairs())):
        yield locator


def _coordinate(locator: str, *flags: str) -> list[str]:
    return ["coordinate", "examples/paper/fig6a.toml", "--run", "refused", "--mode", "client", "--connect", locator,
            "--router-wait", "0", *flags]


def test_refused_clients_are_told_what_to_check(mtls_router, pki: PKI, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    ident = pki["coordinator"]
    good = TlsFiles(str(pki.ca.ca), str(ident.cert), str(ident.key))
    open_session(BusOptions(mode="client", connect=(mtls_router,), extra=good.pairs())).close()  # the control

    plain = "tcp/" + mtls_router.split("/", 1)[1]
    assert main(_coordinate(plain)) == 1
    err = capsys.readouterr().err
    assert f"cannot open a Zenoh session (mode client; connect {plain})" in err
    assert "If the router uses TLS, connect to tls/HOST:PORT and give --tls-ca" in err

    other = Authority(tmp_path / "other", "other-ca")
    stranger = other.issue("coordinator")
    assert main(_coordinate(mtls_router, "--tls-ca", str(other.ca), "--tls-cert", str(stranger.cert),
                            "--tls-key", str(stranger.key))) == 1
    err = capsys.readouterr().err
    assert f"--tls-ca {other.ca} must be the CA that signed the router's certificate" in err
    assert "the router's certificate must name 127.0.0.1" in err

    assert main(_coordinate(mtls_router, "--tls-ca", str(pki.ca.ca))) == 1  # no client certificate
    err = capsys.readouterr().err
    assert "if the router requires mutual TLS, give --tls-cert and --tls-key" in err


def test_tls_without_client_certificates(pki: PKI, tmp_path):
    """A router that shows its certificate but asks for none: clients need only the CA."""
    locator = f"tls/localhost:{free_port()}"
    ident = pki["router"]
    with open_session(BusOptions(mode="router", listen=(locator,),
                                 extra=TlsFiles(cert=str(ident.cert), key=str(ident.key)).pairs())):
        open_session(BusOptions(mode="client", connect=(locator,),
                                extra=TlsFiles(ca=str(pki.ca.ca)).pairs())).close()
        other = Authority(tmp_path / "other", "other-ca")
        with pytest.raises(TransportError, match="cannot open a Zenoh session"):
            open_session(BusOptions(mode="client", connect=(locator,), extra=TlsFiles(ca=str(other.ca)).pairs()))
        with pytest.raises(TransportError):
            open_session(BusOptions(mode="client", connect=("tcp/" + locator.split("/", 1)[1],)))


def test_tls_flags_are_checked_before_anything_starts(pki: PKI, tmp_path, capsys):
    ident = pki["A"]
    code = main(["serve", A, "--name", "A", "--connect", "tcp/127.0.0.1:7447", "--listen", "tls/127.0.0.1:7448",
                 "--tls-ca", str(pki.ca.ca), "--tls-key", str(ident.key)])
    assert code == 2
    err = capsys.readouterr().err
    assert "--tls-key is given without --tls-cert" in err
    assert "--connect tcp/127.0.0.1:7447: TLS flags are given but this endpoint is tcp/" in err
    assert "--listen tls/127.0.0.1:7448: listening on tls/ needs --tls-cert and --tls-key" in err
    not_pem = tmp_path / "ca.txt"
    not_pem.write_text("hello")
    assert main(["watch", "r", "--connect", "tls/127.0.0.1:7447", "--tls-ca", str(not_pem)]) == 2
    assert "is not a PEM file" in capsys.readouterr().err


def test_tls_pairs_map_onto_the_zenoh_configuration(tmp_path):
    (tmp_path / "ca.pem").write_text("-----BEGIN CERTIFICATE-----\n")
    tls = TlsFiles(ca=str(tmp_path / "ca.pem"), cert="c.pem", key="k.pem")
    pairs = dict(tls.pairs())
    assert pairs["transport/link/tls/root_ca_certificate"] == str(tmp_path / "ca.pem")
    for side in ("listen", "connect"):
        assert Path(pairs[f"transport/link/tls/{side}_certificate"]).name == "c.pem"
        assert Path(pairs[f"transport/link/tls/{side}_private_key"]).name == "k.pem"
    assert pairs["transport/link/tls/enable_mtls"] is True
    assert dict(TlsFiles(ca="ca.pem").pairs())["transport/link/tls/enable_mtls"] is False
    assert TlsFiles().pairs() == ()


def test_the_security_module_is_pure():
    """Only cosim_bus/transport/ imports zenoh: the TLS pairs and the rules are plain data."""
    code = "import sys, cosim_bus.security; assert 'zenoh' not in sys.modules, 'zenoh was imported'"
    proc = subprocess.run([COSIM[0], "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr

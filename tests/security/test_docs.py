"""docs/security.md: every ``cosim`` command it shows parses, and the deployment it shows runs as written."""

from __future__ import annotations

import argparse
import itertools
import re
import shlex
import subprocess
import time

import pytest

from cosim_bus.cli import build_parser

from ..bus.conftest import ROOT, cosim

DOC = ROOT / "docs" / "security.md"


def _commands() -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", DOC.read_text(), flags=re.S)
    lines = [line.split(" #")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("cosim ")]


def test_the_guide_shows_the_deployment_commands():
    names = [c.split()[1] for c in _commands()]
    for command in ("acl", "router", "serve", "coordinate", "watch"):
        assert command in names, command


@pytest.mark.parametrize("command", _commands())
def test_each_command_parses_into_what_it_says(command):
    words = shlex.split(command)[1:]
    parser = build_parser()
    args = parser.parse_args(words)
    assert args.func.__name__ == f"cmd_{words[0]}"  # the subcommand the line names
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[words[0]]
    dest = {flag: a.dest for a in sub._actions for flag in a.option_strings}
    # every "--flag value" of the line lands in that option (repeatable flags hold it among their values)
    for flag, value in itertools.pairwise(words):
        if not flag.startswith("--") or value.startswith("--"):
            continue
        got = getattr(args, dest[flag])
        if isinstance(got, list | tuple):
            assert value in [str(v) for v in got], (flag, value, got)
        elif not isinstance(got, bool):
            assert str(got) == value or _number(got) == _number(value), (flag, value, got)


def _number(v: object) -> float | None:
    try:
        return float(str(v))
    except ValueError:
        return None


def test_the_guide_runs_as_shown(procs, pki, tmp_path):
    """The deployment of docs/security.md, its commands as they are written, with this test's certificates
    and a router on loopback in place of router.example.com: access rules, router, the suppliers, a watcher
    and the coordinator; then the budgeted supplier, whose refusal's advice (eps0 = 0.5) makes the run go."""
    from ..bus.conftest import free_port, wait_port

    port = free_port()
    files = {"secrets/ca.pem": pki.ca.ca, "secrets/acl.json5": tmp_path / "acl.json5"}
    for cn in ("router", "A", "B", "coordinator", "ops"):
        files[f"secrets/{cn}.pem"], files[f"secrets/{cn}.key"] = pki[cn].cert, pki[cn].key

    def as_run(command: str, *more: str) -> list[str]:
        words = [str(files.get(w, w)) for w in shlex.split(command)[1:]]
        words = [w.replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}")
                 .replace("tls/router.example.com:7447", f"tls/127.0.0.1:{port}") for w in words]
        return [*words, *more]

    acl, router, serve_a, coordinate, watch, serve_budget = _commands()
    assert cosim(*as_run(acl)).returncode == 0
    procs.start(as_run(router), "router")
    wait_port(port)
    serve_b = serve_a.replace("paper_a.py:SubsystemA --name A", "paper_b.py:SubsystemB --name B").replace(
        "secrets/A.pem --tls-key secrets/A.key", "secrets/B.pem --tls-key secrets/B.key")
    procs.start(as_run(serve_a), "A")
    procs.start(as_run(serve_b), "B")
    watcher = procs.start(as_run(watch, "--timeout", "60"), "watch")
    short = ("--no-plots", "--set", "run.t_end=3")
    done = cosim(*as_run(coordinate, "--out", str(tmp_path / "run"), *short))
    assert done.returncode == 0, done.stdout + done.stderr
    assert watcher.wait(30) == 0 and "[completed] step 30/30" in procs.log("watch")

    # the budgeted supplier of the guide, with B served again for the new coordination
    procs.start(as_run(serve_budget), "A-budget")
    procs.start(as_run(serve_b), "B-again")
    refused = cosim(*as_run(coordinate, "--out", str(tmp_path / "far"), *short))
    assert refused.returncode == 2 and "lower coordinator.eps0 to 0.5" in refused.stderr, refused.stderr
    advised = cosim(*as_run(coordinate, "--out", str(tmp_path / "near"), *short, "--set", "coordinator.eps0=0.5"))
    assert advised.returncode == 0, advised.stdout + advised.stderr
    assert "subsystem A: exact z-queries, no windows" in advised.stdout


def _made_files() -> list[str]:
    """The files the guide makes and names: the certificates block's keys, requests and certificates, and
    every file its commands are given or write."""
    text = DOC.read_text()
    block = next(b for b in re.findall(r"```sh\n(.*?)```", text, flags=re.S) if "openssl req -x509" in b)
    folder = re.search(r"^mkdir -p (\S+) .*&& cd \1$", block, flags=re.M)
    assert folder is not None, "the certificates are made in a folder of their own"
    ids = {"router", "coordinator", "A", *re.findall(r"issue (\w+)", block)} - {"IDENTITY"}
    made = [f"{folder.group(1)}/{name}" for name in ("ca.key", "ca.pem", "ca.srl")]
    made += [f"{folder.group(1)}/{cn}.{ext}" for cn in sorted(ids) for ext in ("key", "csr", "pem")]
    for command in _commands():
        words = shlex.split(command)
        made += [value for flag, value in itertools.pairwise(words)
                 if flag in ("--tls-ca", "--tls-cert", "--tls-key", "--config", "--out")]
    return made


def test_the_keys_and_certificates_the_guide_makes_stay_out_of_git():
    """The guide makes its CA, keys and certificates in a folder of their own, which git ignores, and names
    them there in every command: `git status` offers none of them for a commit."""
    if subprocess.run(["git", "-C", str(ROOT), "rev-parse"], capture_output=True).returncode != 0:
        pytest.skip("not a git checkout")
    made = _made_files()
    assert "secrets/ca.key" in made and "secrets/A.key" in made and "secrets/acl.json5" in made
    assert all(f.startswith("secrets/") for f in made), [f for f in made if not f.startswith("secrets/")]
    probes = [*made, "A.key", "services/router.key", "deploy/ops-key.pem"]  # a key anywhere else too
    proc = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "--no-index", "--verbose", "--non-matching",
                           *probes], capture_output=True, text=True)
    ignored = {line.split("\t")[-1]: not line.startswith("::") for line in proc.stdout.splitlines()}
    assert [p for p in probes if not ignored.get(p)] == []


def test_a_refused_client_keeps_trying_for_router_wait_then_says_what_to_check(procs, pki):
    """What the guide says of a refused client: it tries again for --router-wait seconds, as for a router
    that is not there yet, and then exits 1 with what to check; with --router-wait 0 at the first refusal."""
    from .conftest import start_router

    ident = pki["router"]
    locator = start_router(procs, "--tls-ca", str(pki.ca.ca), "--tls-cert", str(ident.cert),
                           "--tls-key", str(ident.key))
    serve = ("serve", "services/paper_a.py:SubsystemA", "--name", "A", "--run", "refused", "--mode", "client",
             "--connect", locator, "--tls-ca", str(pki.ca.ca))  # no client certificate for an mTLS router
    started = time.monotonic()
    waited = cosim(*serve, "--router-wait", "2")
    took = time.monotonic() - started
    assert waited.returncode == 1, waited.stdout + waited.stderr
    assert f"no router reachable yet at {locator}; retrying for up to 2 s" in waited.stdout
    assert "if the router requires mutual TLS, give --tls-cert and --tls-key" in waited.stderr
    assert took > 1.0  # tried again until the last try that fits in the 2 s
    at_once = cosim(*serve, "--router-wait", "0")
    assert at_once.returncode == 1 and "retrying" not in at_once.stdout
    assert "if the router requires mutual TLS, give --tls-cert and --tls-key" in at_once.stderr

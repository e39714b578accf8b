"""docker-compose.yml and the Dockerfile describe commands that exist (no Docker engine is needed)."""

from __future__ import annotations

import yaml

from cosim_bus.cli import build_parser
from cosim_bus.config import load_system

from .conftest import ROOT


def test_compose_commands_parse_and_name_real_files():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"router", "supplier-a", "supplier-b", "coordinator"}
    parser = build_parser()
    runs = set()
    for name, svc in services.items():
        args = parser.parse_args(svc["command"])
        if args.command in ("serve", "coordinate"):
            runs.add(args.run)
            assert args.connect == ["tcp/router:7447"], name
        if args.command == "serve":
            path = args.target.rpartition(":")[0]
            assert (ROOT / path).is_file(), path
        if args.command == "coordinate":
            system = load_system(ROOT / args.system)
            served = {n for s in services.values() if s["command"][0] == "serve"
                      for n in parser.parse_args(s["command"]).name}
            assert served == {s.name for s in system.config.subsystems}
    assert runs == {"demo"}
    # the demo ends with the coordinator: the guide's command stops the rest then, and the coordinator is the
    # first to exit (it does not stop the services, whose exit would end the demo before its plots)
    assert not parser.parse_args(services["coordinator"]["command"]).stop_services
    guide = (ROOT / "docs" / "multi-machine.md").read_text()
    assert "docker compose up --build --exit-code-from coordinator " in guide
    assert "docker compose up --build --exit-code-from coordinator\n" in (ROOT / "docker-compose.yml").read_text()
    dockerfile = (ROOT / "Dockerfile").read_text()
    for line in dockerfile.splitlines():
        if line.startswith("COPY "):
            for src in line.split()[1:-1]:
                assert (ROOT / src).exists(), src

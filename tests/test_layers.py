"""The package's layers, from its own imports: nothing inside it imports the package root; below the
configuration layer nothing reads the system file's pydantic models (the runtime takes the frozen settings
of ``cosim_bus.config.resolved`` and a ``SystemFile``); only the transport imports zenoh."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cosim_bus"


def imports(path: Path) -> list[tuple[str, tuple[str, ...]]]:
    """(absolute module, names) of every import in ``path``, relative imports resolved."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    package = parts[:-1]  # the package a relative import starts from (an __init__.py's own folder)
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.append((module, tuple(alias.name for alias in node.names)))
    return found


def modules(under: str) -> list[Path]:
    return sorted((PACKAGE / under).rglob("*.py")) if (PACKAGE / under).is_dir() else [PACKAGE / under]


def test_nothing_inside_the_package_imports_its_root():
    offenders = [f"{p.relative_to(PACKAGE.parent)}: from cosim_bus import {', '.join(names)}"
                 for p in sorted(PACKAGE.rglob("*.py")) if p != PACKAGE / "__init__.py"
                 for module, names in imports(p) if module == "cosim_bus" and names
                 and not all((PACKAGE / f"{n}.py").is_file() or (PACKAGE / n).is_dir() for n in names)]
    assert offenders == []


def test_the_runtime_reads_resolved_settings_not_the_file_models():
    allowed = {"SystemFile", "resolved"}
    offenders = []
    for p in modules("runtime"):
        for module, names in imports(p):
            if module == "cosim_bus.config" and set(names) - allowed:
                offenders.append(f"{p.name}: {', '.join(sorted(set(names) - allowed))}")
            elif module.startswith("cosim_bus.config.") and module != "cosim_bus.config.resolved":
                offenders.append(f"{p.name}: {module}")
            elif module.split(".")[0] == "pydantic":
                offenders.append(f"{p.name}: pydantic")
    assert offenders == []


def test_only_the_transport_imports_zenoh():
    offenders = [str(p.relative_to(PACKAGE)) for p in sorted(PACKAGE.rglob("*.py"))
                 if any(module.split(".")[0] == "zenoh" for module, _ in imports(p))
                 and p.relative_to(PACKAGE).parts[0] != "transport"]
    assert offenders == []


def test_the_resolved_settings_are_frozen_plain_data():
    import dataclasses

    import pytest

    from cosim_bus.config import load_system

    system = load_system(PACKAGE.parent / "examples" / "electric" / "scalar.toml")
    settings = system.settings
    assert settings is system.settings  # resolved once
    assert settings.run.steps == round(settings.run.t_end / settings.run.dt)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.run.dt = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        settings.subsystems[0].inputs["x"] = None  # type: ignore[index]
    for s in settings.subsystems:
        for link in s.inputs.values():
            assert all(isinstance(src, str) and isinstance(gain, float) for src, gain in link.terms)
    assert settings.dump == system.config.model_dump(mode="json", by_alias=True)

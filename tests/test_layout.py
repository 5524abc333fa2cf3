"""The architecture's arrows, read from the source with ast (every import counts: module level,
inside functions and under TYPE_CHECKING alike, since each one ties the modules together).

- ``sitl/`` (the vehicle emulator) never imports the service or the simulations built on it,
  with no exception: the batch simulator lives in ``geoavoid_mav.sim`` and imports sitl's
  batched dynamics and cascade (sim -> sitl is the allowed direction);
- ``geoavoid_mav.sim`` never imports the CLI (ground-station operations live in
  ``geoavoid_mav.ground``, which both use);
- no import cycle inside ``geoavoid_mav.mavlink``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.tools.processes import REPO_ROOT

pytestmark = [pytest.mark.unit]

def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_module(name: str) -> bool:
    base = REPO_ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports_of(path: Path) -> set[str]:
    """The modules ``path`` imports (absolute names; ``from pkg import mod`` names pkg.mod)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.add(module)
            found.update(
                f"{module}.{alias.name}"
                for alias in node.names
                if _is_module(f"{module}.{alias.name}")
            )
    return found


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _violations(files: list[Path], forbidden: tuple[str, ...]) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for path in files:
        bad = {m for m in imports_of(path) if any(_within(m, f) for f in forbidden)}
        if bad:
            out[path.relative_to(REPO_ROOT).as_posix()] = bad
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as its modules in order (first repeated last), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)) is not None:
            return cycle
    return None


def test_sitl_never_imports_the_service_or_the_simulations() -> None:
    files = sorted((REPO_ROOT / "sitl").rglob("*.py"))
    assert len(files) >= 20  # the package's modules were found
    assert _violations(files, ("geoavoid_mav.service", "geoavoid_mav.sim")) == {}


def test_the_simulations_never_import_the_cli() -> None:
    files = sorted((REPO_ROOT / "geoavoid_mav" / "sim").rglob("*.py"))
    assert files, "geoavoid_mav/sim has moved: update this test"
    assert _violations(files, ("geoavoid_mav.cli",)) == {}


def test_no_import_cycle_inside_the_mavlink_package() -> None:
    package = "geoavoid_mav.mavlink"
    graph = {
        _module_name(path): {m for m in imports_of(path) if _within(m, package) and m != package}
        for path in sorted((REPO_ROOT / "geoavoid_mav" / "mavlink").glob("*.py"))
        if path.name != "__init__.py"
    }
    assert len(graph) >= 10  # the package's modules were found
    assert find_cycle(graph) is None, find_cycle(graph)


def test_the_checks_see_what_they_look_for() -> None:
    """The reader and the cycle search on a known case: the old circle of the mavlink package
    and a function-level, relative and TYPE_CHECKING import are all found."""
    old = {
        "m.commands": {"m.link"},
        "m.link": {"m.messages", "m.profiles"},
        "m.profiles": {"m.commands", "m.messages"},
        "m.messages": set(),
    }
    assert find_cycle(old) == ["m.commands", "m.link", "m.profiles", "m.commands"]
    assert find_cycle({**old, "m.profiles": {"m.messages"}}) is None
    commands = imports_of(REPO_ROOT / "geoavoid_mav" / "mavlink" / "commands.py")
    assert "geoavoid_mav.mavlink.link" in commands  # under TYPE_CHECKING
    assert "geoavoid_mav.mavlink.command_spec" in commands
    batch = imports_of(REPO_ROOT / "geoavoid_mav" / "sim" / "batch.py")
    assert "geoavoid_mav.sim.fullstack" in batch  # inside a function
    assert "geoavoid_mav.service.config" in batch  # inside a method
    assert "sitl.control.batch" in batch  # the direction sim -> sitl is seen too

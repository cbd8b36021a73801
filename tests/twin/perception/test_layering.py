"""The perception package's inside: no import cycles, a core free of the twin's env and sensor."""

from __future__ import annotations

import ast
from pathlib import Path

import twin.perception

PACKAGE = Path(twin.perception.__file__).parent
# the adapters (and the CLI) may import the twin's scene, sensor, snapshots and MuJoCo
ADAPTERS = {"frames", "generate", "rebuild", "thumbnail", "cli", "synthetic", "packed"}
ADAPTERS |= {"structured_light"}
FORBIDDEN_IN_CORE = ("twin.env", "twin.scene", "twin.sensor", "twin.snapshot", "twin.fill")
FORBIDDEN_IN_CORE += ("twin.rotations", "mujoco")


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside functions."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def _graph() -> dict[str, set[str]]:
    mods = {p.stem: p for p in PACKAGE.rglob("*.py") if p.stem != "__init__"}
    graph = {}
    for name, path in mods.items():
        graph[name] = {
            m.removeprefix("twin.perception.")
            for m in _imports(path)
            if m.startswith("twin.perception.") and m.removeprefix("twin.perception.") in mods
        } - {name}
    return graph


def test_no_import_cycles() -> None:
    graph = _graph()
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for dep in graph[node]:
            if state.get(dep) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*trail, node, dep]))
            if dep not in state:
                visit(dep, [*trail, node])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [])


def test_core_imports_no_twin_env_and_no_adapter() -> None:
    bad = []
    for path in PACKAGE.rglob("*.py"):
        if path.stem in ADAPTERS:
            continue
        for mod in _imports(path):
            if (
                mod.startswith(FORBIDDEN_IN_CORE)
                or mod.removeprefix("twin.perception.") in ADAPTERS
            ):
                bad.append(f"{path.name} imports {mod}")
    assert not bad, bad


def test_no_module_writes_into_a_model() -> None:
    for path in PACKAGE.rglob("*.py"):
        assert "__dict__[" not in path.read_text(), path.name

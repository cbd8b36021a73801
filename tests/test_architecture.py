"""The allowed import directions of docs/architecture.md, held by parsing every module.

Every ``import`` and ``from ... import`` is read with `ast`, at the top of a file or inside a
function (a lazy import breaks a layer as much as a top-level one). Relative imports are
resolved against the importing module. A rule names the importing package (longest prefix
wins) and the first-party or third-party packages it must not reach.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "demos_store", "trainer", "server")

# importing package -> module prefixes it must not import
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "twin": ("demos_store", "trainer", "server"),
    "demos_store": ("twin", "trainer", "server"),
    "trainer": ("server",),
    "server.core": ("server.web", "server.viser", "fastapi", "starlette", "uvicorn", "viser"),
    "server.web": ("server.viser", "viser"),
    "server.viser": ("server.web", "fastapi", "starlette", "uvicorn"),
}
# the sanctioned exceptions, each with its reason (docs/architecture.md)
ALLOWED: dict[str, tuple[str, ...]] = {
    # the house CLI failure helper (stdlib + typer) lives in the lowest CLI-bearing package
    "twin.cli": ("demos_store.cli_exit",),
    "twin.perception.cli": ("demos_store.cli_exit",),
}


def module_name(path: Path, root: Path = REPO) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, root: Path = REPO) -> set[str]:
    """Every module ``path`` imports, top level or inside functions (relative ones resolved)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return found


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _rule(module: str) -> str | None:
    owners = [p for p in FORBIDDEN if _within(module, p)]
    return max(owners, key=len) if owners else None


def violations(root: Path = REPO) -> list[str]:
    bad = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            module = module_name(path, root)
            owner = _rule(module)
            if owner is None:
                continue
            allowed = ALLOWED.get(module, ())
            for target in sorted(imports(path, root)):
                if any(_within(target, a) for a in allowed):
                    continue
                hit = next((f for f in FORBIDDEN[owner] if _within(target, f)), None)
                if hit is not None:
                    bad.append(f"{module} imports {target} ({owner} must not import {hit})")
    return bad


def test_no_import_breaks_the_allowed_direction() -> None:
    bad = violations()
    assert not bad, "imports against docs/architecture.md:\n  " + "\n  ".join(bad)


def test_the_checker_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    """A broken direction hidden in a function or written relatively is still found."""
    (tmp_path / "twin").mkdir()
    (tmp_path / "twin" / "__init__.py").write_text("")
    (tmp_path / "twin" / "lazy.py").write_text("def f():\n    from trainer import config\n")
    (tmp_path / "server" / "core").mkdir(parents=True)
    (tmp_path / "server" / "__init__.py").write_text("")
    (tmp_path / "server" / "core" / "__init__.py").write_text("")
    (tmp_path / "server" / "core" / "x.py").write_text("from ..web import app\nimport fastapi\n")
    for package in ("demos_store", "trainer"):
        (tmp_path / package).mkdir()
    bad = violations(tmp_path)
    assert any(b.startswith("twin.lazy imports trainer") for b in bad), bad
    assert any(b.startswith("server.core.x imports server.web") for b in bad), bad
    assert any(b.startswith("server.core.x imports fastapi") for b in bad), bad

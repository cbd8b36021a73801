"""`trainer/__init__.py` names every module of the package (it once listed 8 of them)."""

from __future__ import annotations

from pathlib import Path

import trainer


def test_the_package_docstring_names_every_module() -> None:
    modules = sorted(p.stem for p in Path(trainer.__file__).parent.glob("*.py"))
    missing = [m for m in modules if m != "__init__" and f"`{m}`" not in (trainer.__doc__ or "")]
    assert not missing, f"add {missing} to trainer/__init__.py's module list"

"""The methods a configs folder offers: one per ``<name>.yaml``, with its one-line description.

A job names its method by file stem (`trainer.jobs.resolve_config` opens ``<configs>/<name>.yaml``),
so the stems are the method names; subfolders (``configs/paper/``) are presets for
``avstudio train --config``, not job methods. This module reads only the YAML's top-level
``description`` and ``trainer_type`` (no torch, no full validation: that is `resolve_config`'s
job), so the studio can list the methods and refuse an unknown one in milliseconds.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

METHOD_RE = re.compile(r"^[a-z0-9_]{1,32}$")
# The paper's three first (the studio's long-standing order), then the rest by name.
PAPER_ORDER = ("ref", "rl_il", "rl")


@dataclass(frozen=True)
class MethodInfo:
    """One selectable method: its name (the config's stem), description and algorithm."""

    name: str
    description: str
    trainer_type: str

    def view(self) -> dict[str, Any]:
        return asdict(self)


def method_names(configs_dir: str | Path) -> list[str]:
    """The method names `configs_dir` offers, in `PAPER_ORDER` then by name."""
    stems = {p.stem for p in Path(configs_dir).glob("*.yaml") if METHOD_RE.match(p.stem)}
    first = [m for m in PAPER_ORDER if m in stems]
    return first + sorted(stems - set(first))


def _info(path: Path) -> MethodInfo:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        data = None  # listed anyway: submitting it gives resolve_config's precise reason
    data = data if isinstance(data, dict) else {}
    description = data.get("description")
    trainer_type = data.get("trainer_type", "ppo")
    return MethodInfo(
        name=path.stem,
        description=description.strip() if isinstance(description, str) else "",
        trainer_type=trainer_type if isinstance(trainer_type, str) else "ppo",
    )


def list_methods(configs_dir: str | Path) -> list[MethodInfo]:
    """Every method of `configs_dir` with its description, in `method_names` order."""
    return [_info(Path(configs_dir) / f"{name}.yaml") for name in method_names(configs_dir)]


def unknown_method_message(method: str, configs_dir: str | Path) -> str | None:
    """None when `configs_dir` has `method`; else a sentence naming the valid ones."""
    names = method_names(configs_dir)
    if method in names:
        return None
    shown = method if len(method) <= 40 else method[:40] + "..."
    return f"unknown method {shown!r}: the methods are {', '.join(names) or '(none)'}"

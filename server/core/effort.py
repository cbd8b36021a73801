"""What the studio knows of each policy version, for the effort accounting of `demos_store`.

`demos_store.effort_versions` does the arithmetic over the store; this module gives it the
versions: every version of the registry (oldest first) with its config's demo selection
(``config.yaml``'s ``demos``), the episode ids it trained on when its meta's ``source`` lists
them (``demo_ids``), when it was made (``meta.json``'s ``created_at``) and its inference success
rate (``InferenceStats.per_version``: every inference episode of the version, all runs).
"""

from __future__ import annotations

import logging
import sqlite3
import time
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from demos_store import DemoStore
from demos_store.effort_versions import EffortReport, VersionInput, effort_report
from server.core.inference_stats import InferenceStats
from trainer.policies import PolicyRegistry
from trainer.policy_errors import PolicyError

log = logging.getLogger("avstudio.effort")


def _created_at(registry: PolicyRegistry, info: Any) -> float:
    """meta.json's ISO ``created_at`` as unix seconds; unreadable: the file's own mtime."""
    try:
        return datetime.fromisoformat(info.created_at).timestamp()
    except (TypeError, ValueError):
        try:
            return (registry.path(info.version) / "meta.json").stat().st_mtime
        except (OSError, PolicyError):
            return time.time()


def _selection(registry: PolicyRegistry, version: str) -> tuple[dict[str, Any], ...]:
    try:
        config = yaml.safe_load((registry.path(version) / "config.yaml").read_text())
    except (OSError, yaml.YAMLError, PolicyError) as exc:
        log.warning("policy %s: no demo selection (%s)", version, exc)
        return ()
    demos = config.get("demos") if isinstance(config, dict) else None
    return tuple(d for d in demos or () if isinstance(d, dict))


def version_inputs(
    registry: PolicyRegistry | None, stats: Iterable[dict[str, Any]]
) -> list[VersionInput]:
    """Every registry version, oldest first, with its inference success (None: never run)."""
    if registry is None:
        return []
    by_version = {s["policy_version"]: s for s in stats}
    out = []
    for info in registry.list():
        ids = info.source.get("demo_ids")
        ran = by_version.get(info.version)
        out.append(
            VersionInput(
                version=info.version,
                created_at=_created_at(registry, info),
                method=info.method,
                selection=_selection(registry, info.version),
                demo_ids=tuple(str(i) for i in ids) if isinstance(ids, list) else None,
                success_rate=float(ran["success_rate"]) if ran else None,
                inference_episodes=int(ran["episodes"]) if ran else 0,
            )
        )
    return out


def studio_effort(studio: Any) -> EffortReport:
    """The report of a running studio (`server.core.studio.Studio`)."""
    versions = version_inputs(studio.policies, studio.inference.stats.per_version())
    return effort_report(studio.store, versions)


def data_dir_versions(data_dir: Path) -> list[VersionInput]:
    """The versions of a studio data directory, for ``avstudio demos effort|export``; creates
    nothing (no registry or inference file: no versions, or versions without success)."""
    policies, inference = Path(data_dir) / "policies", Path(data_dir) / "inference.sqlite"
    if not policies.is_dir():
        return []
    stats: list[dict[str, Any]] = []
    if inference.is_file():
        try:
            reader = InferenceStats(inference)
            try:
                stats = reader.per_version()
            finally:
                reader.close()
        except sqlite3.Error as exc:
            log.warning("%s: inference stats unreadable (%s)", inference, exc)
    return version_inputs(PolicyRegistry(policies), stats)


def data_dir_effort(store: DemoStore, data_dir: Path) -> EffortReport:
    return effort_report(store, data_dir_versions(data_dir))

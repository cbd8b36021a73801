"""Success gained per human hour, per policy version (Fleet-DAgger's return on human effort).

The store knows the demos, not the policies: the caller (the studio, `server.core.effort`)
says what each version is (`VersionInput`: its demo selection or the ids it trained on, when it
was made, its inference success rate) and this module does the arithmetic over the store:

- **demos**: the ids the version recorded, else its config's demo selection replayed on this
  store with ``created_at`` before the version was made (parts in order, oldest first, as the
  trainer takes them: `demos_store.datasets.select_ids`). A replay sees today's reviews: a demo
  rejected after the training is not counted, one accepted after it is.
- **human_s**: the sum of those demos' human seconds (`demos_store.effort.EpisodeEffort`),
  **new_human_s** that of the demos its baseline did not train on.
- **baseline**: the nearest earlier version (in the caller's order) with inference episodes;
  **success_gain** = its success rate minus the baseline's; **gain_per_human_hour** =
  success_gain / (human_s / 3600) and **gain_per_new_human_hour** = success_gain /
  (new_human_s / 3600). Rates are fractions (0.12 = 12 percentage points).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from demos_store.datasets import Part, select_ids
from demos_store.effort import EpisodeEffort, OperatorEffort, episode_efforts, operator_efforts
from demos_store.errors import SelectionError
from demos_store.records import EpisodeFilter

if TYPE_CHECKING:
    from demos_store.store import DemoStore

DEMOS_FROM = ("recorded ids", "selection replayed", "no demos")


@dataclass(frozen=True)
class VersionInput:
    """What the caller knows of one policy version."""

    version: str
    created_at: float  # unix seconds
    method: str = ""
    selection: tuple[Mapping[str, Any], ...] = ()  # the config's demos: mode, status, fault, limit
    demo_ids: tuple[str, ...] | None = None  # the ids it trained on, when the trainer kept them
    success_rate: float | None = None  # inference success, None without inference episodes
    inference_episodes: int = 0


@dataclass(frozen=True)
class VersionEffort:
    """One version's demos, their human time and what they bought."""

    version: str
    method: str
    created_at: float
    demos_from: str  # one of DEMOS_FROM
    demos: int
    human_s: float
    new_demos: int
    new_human_s: float
    operators: dict[str, float]  # human seconds of its demos per operator
    success_rate: float | None
    inference_episodes: int
    baseline_version: str | None
    baseline_success_rate: float | None
    success_gain: float | None
    gain_per_human_hour: float | None
    gain_per_new_human_hour: float | None
    missing_demos: int = 0  # recorded ids this store does not hold

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class EffortReport:
    """Everything the operators page, the CLI and the export show."""

    operators: list[OperatorEffort]
    versions: list[VersionEffort]
    episodes: list[EpisodeEffort] = field(default_factory=list)

    def as_dict(self, *, with_episodes: bool = False) -> dict[str, Any]:
        out: dict[str, Any] = {
            "operators": [o.as_dict() for o in self.operators],
            "versions": [v.as_dict() for v in self.versions],
            "totals": totals(self.operators),
        }
        if with_episodes:
            out["episodes"] = [asdict(e) for e in self.episodes]
        return out


def totals(operators: Iterable[OperatorEffort]) -> dict[str, Any]:
    rows = list(operators)
    keys = ("demos_recorded", "demos_accepted", "demos_rejected", "demos_pending")
    out: dict[str, Any] = {k: sum(getattr(r, k) for r in rows) for k in keys}
    for key in ("teleop_s", "claim_s", "claim_to_accept_s", "human_s"):
        out[key] = sum(getattr(r, key) for r in rows)
    out["faults_cleared"] = sum(r.faults_cleared for r in rows)
    out["operators"] = len(rows)
    return out


def selection_parts(selection: Iterable[Mapping[str, Any]], until: float) -> list[Part]:
    """A config's demo selection as store parts, bounded to demos made before `until`."""
    parts = []
    for number, spec in enumerate(selection, start=1):
        unknown = set(spec) - {"mode", "status", "fault", "limit"}
        if unknown:
            raise SelectionError(f"demo selection part {number}: unknown keys {sorted(unknown)}")
        flt = EpisodeFilter(
            mode=spec.get("mode"), status=spec.get("status", "accepted"),
            has_fault=spec.get("fault"), until=until,
        )  # fmt: skip
        parts.append(Part(flt, spec.get("limit")))
    return parts


def _ids(store: DemoStore, item: VersionInput) -> tuple[list[str], str]:
    if item.demo_ids is not None:
        return list(item.demo_ids), DEMOS_FROM[0]
    if not item.selection:
        return [], DEMOS_FROM[2]
    ids, _ = select_ids(store, selection_parts(item.selection, item.created_at), strict=False)
    return ids, DEMOS_FROM[1]


def _per_hour(gain: float | None, seconds: float) -> float | None:
    return gain / (seconds / 3600.0) if gain is not None and seconds > 0 else None


def version_efforts(
    store: DemoStore, versions: Sequence[VersionInput], episodes: list[EpisodeEffort]
) -> list[VersionEffort]:
    """One row per version, in the caller's order (oldest first)."""
    cost = {e.id: e for e in episodes}
    out: list[VersionEffort] = []
    trained: dict[str, set[str]] = {}
    baseline: VersionInput | None = None
    for item in versions:
        ids, demos_from = _ids(store, item)
        held = [cost[i] for i in ids if i in cost]
        before = trained.get(baseline.version, set()) if baseline else set()
        new = [e for e in held if e.id not in before]
        operators: dict[str, float] = defaultdict(float)
        for e in held:
            operators[e.operator] += e.human_s
        gain = None
        if baseline is not None and item.success_rate is not None:
            gain = item.success_rate - (baseline.success_rate or 0.0)
        human_s, new_s = sum(e.human_s for e in held), sum(e.human_s for e in new)
        out.append(
            VersionEffort(
                version=item.version,
                method=item.method,
                created_at=item.created_at,
                demos_from=demos_from,
                demos=len(held),
                human_s=human_s,
                new_demos=len(new),
                new_human_s=new_s,
                operators=dict(operators),
                success_rate=item.success_rate,
                inference_episodes=item.inference_episodes,
                baseline_version=baseline.version if baseline else None,
                baseline_success_rate=baseline.success_rate if baseline else None,
                success_gain=gain,
                gain_per_human_hour=_per_hour(gain, human_s),
                gain_per_new_human_hour=_per_hour(gain, new_s),
                missing_demos=len(ids) - len(held),
            )
        )
        trained[item.version] = {e.id for e in held}
        if item.success_rate is not None and item.inference_episodes > 0:
            baseline = item
    return out


def effort_report(store: DemoStore, versions: Sequence[VersionInput] = ()) -> EffortReport:
    """Operators, versions and every demo's cost, in one pass over the store."""
    episodes = episode_efforts(store)
    return EffortReport(
        operators=operator_efforts(store, episodes),
        versions=version_efforts(store, versions, episodes),
        episodes=episodes,
    )


VersionSource = Callable[[Path], Sequence[VersionInput]]
_sources: list[VersionSource] = []


def set_version_source(source: VersionSource | None) -> VersionSource | None:
    """Who knows a data directory's policy versions: the `avstudio` root plugs in the studio's
    (`server.core.effort.data_dir_versions`); `demos_store` alone knows none (operators only).
    Returns the source it replaces."""
    previous = _sources[0] if _sources else None
    _sources[:] = [source] if source is not None else []
    return previous


def versions_for(data_dir: Path) -> list[VersionInput]:
    """The policy versions of a data directory, from the plugged-in source (none: [])."""
    return list(_sources[0](data_dir)) if _sources else []


def knows_versions() -> bool:
    """Whether a version source is plugged in (else the tables say where versions show)."""
    return bool(_sources)

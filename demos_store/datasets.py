"""Training datasets: pick episodes by filter and count, flatten them into transition arrays.

A selection is a list of parts, e.g. the paper's REF set::

    build_dataset(store, [Part.of(100, mode="vr"), Part.of(250, mode="av", has_fault=True)])

Each part takes the oldest matching episodes (``created_at``, then id) not taken by an earlier
part, so the same store and selection always give the same arrays in the same order.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from demos_store.episode import LABELS
from demos_store.errors import SelectionError
from demos_store.records import EpisodeFilter
from demos_store.store import DemoStore

_UNSET: Any = object()


@dataclass(frozen=True)
class Part:
    """``limit`` episodes (None: all) matching ``filter``."""

    filter: EpisodeFilter
    limit: int | None = None

    @classmethod
    def of(cls, limit: int | None = None, *, status: str | None = _UNSET, **filters: Any) -> Part:
        """Shorthand; status defaults to 'accepted' (pass status=None for every status)."""
        status = "accepted" if status is _UNSET else status
        return cls(EpisodeFilter(status=status, **filters), limit)

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> Part:
        """From config, e.g. ``{"limit": 250, "mode": "av", "has_fault": true}``."""
        spec = dict(spec)
        limit = spec.pop("limit", None)
        try:
            return cls.of(limit, **spec)
        except TypeError as exc:
            raise SelectionError(f"bad selection part {spec}: {exc}") from exc


def parse_selection(text: str) -> list[Part]:
    """Parse ``"100:mode=vr;250:mode=av,has_fault=true"`` (limit ``*`` = all) for the CLI."""
    parts = []
    for chunk in filter(None, (c.strip() for c in text.split(";"))):
        limit_text, _, rest = chunk.partition(":")
        spec: dict[str, Any] = {}
        if limit_text.strip() not in ("*", ""):
            try:
                spec["limit"] = int(limit_text)
            except ValueError as exc:
                raise SelectionError(f"selection part {chunk!r}: limit must be a number") from exc
        for pair in filter(None, (p.strip() for p in rest.split(","))):
            key, eq, value = pair.partition("=")
            if not eq:
                raise SelectionError(f"selection part {chunk!r}: expected key=value, got {pair!r}")
            spec[key.strip()] = _parse_value(value.strip())
        parts.append(Part.from_dict(spec))
    if not parts:
        raise SelectionError("empty selection")
    return parts


def _parse_value(value: str) -> Any:
    lowered = value.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null", "any"):
        return None
    return value


@dataclass
class TrainingArrays:
    """Transitions ready for the trainer; row i of every array is one (s, a, r, s') sample.

    ``dones`` is ``terminations`` only (a truncated episode is not a terminal state for
    bootstrapping); ``truncations`` is kept beside it. ``episode_index[i]`` indexes
    ``episode_ids``.
    """

    obs: np.ndarray
    actions: np.ndarray
    next_obs: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    truncations: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    episode_index: np.ndarray
    episode_ids: list[str]
    parts: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.obs.shape[0])


def _weight_table(label_weights: Mapping[int | str, float] | None) -> dict[int, float]:
    table = dict.fromkeys(LABELS.values(), 1.0)
    for key, weight in (label_weights or {}).items():
        label = LABELS.get(key) if isinstance(key, str) else key
        if label not in table:
            raise SelectionError(f"label_weights key {key!r} is not a label {LABELS}")
        table[label] = float(weight)
    return table


def select_ids(store: DemoStore, parts: Iterable[Part], *, strict: bool = True) -> tuple:
    """Episode ids of a selection in order, plus a per-part summary."""
    taken: list[str] = []
    seen: set[str] = set()
    summary = []
    for number, part in enumerate(parts, start=1):
        if part.limit is not None and part.limit < 0:
            raise SelectionError(f"part {number}: limit must be >= 0")
        got: list[str] = []
        for record in store.list(part.filter):
            if part.limit is not None and len(got) >= part.limit:
                break
            if record.id not in seen:
                got.append(record.id)
                seen.add(record.id)
        if strict and part.limit is not None and len(got) < part.limit:
            raise SelectionError(
                f"part {number} ({part.filter.describe()}) asks for {part.limit} episodes, the "
                f"store has {len(got)}: record more, or pass strict=False to take what there is"
            )
        taken += got
        summary.append({"filter": part.filter.describe(), "limit": part.limit, "taken": len(got)})
    return taken, summary


def build_dataset(
    store: DemoStore,
    parts: Iterable[Part],
    *,
    label_weights: Mapping[int | str, float] | None = None,
    strict: bool = True,
) -> TrainingArrays:
    """Flatten the selected episodes into transition arrays (deterministic order)."""
    ids, summary = select_ids(store, parts, strict=strict)
    weights_by_label = _weight_table(label_weights)
    episodes = [store.get(i) for i in ids]
    dims = {(e.observations.shape[1], e.actions.shape[1]) for e in episodes}
    if len(dims) > 1:
        raise SelectionError(f"selected episodes mix (obs_dim, act_dim) {sorted(dims)}")
    obs_dim, act_dim = dims.pop() if dims else (0, 0)

    def cat(arrays: list[np.ndarray], dtype: Any, width: int | None = None) -> np.ndarray:
        if arrays:
            return np.concatenate(arrays).astype(dtype, copy=False)
        return np.zeros((0,) if width is None else (0, width), dtype=dtype)

    labels = cat([e.labels for e in episodes], np.int8)
    lookup = np.vectorize(weights_by_label.__getitem__, otypes=[np.float32])
    return TrainingArrays(
        obs=cat([e.observations[:-1] for e in episodes], np.float32, obs_dim),
        actions=cat([e.actions for e in episodes], np.float32, act_dim),
        next_obs=cat([e.observations[1:] for e in episodes], np.float32, obs_dim),
        rewards=cat([e.rewards for e in episodes], np.float32),
        dones=cat([e.terminations for e in episodes], np.bool_),
        truncations=cat([e.truncations for e in episodes], np.bool_),
        labels=labels,
        weights=lookup(labels) if labels.size else np.zeros(0, np.float32),
        episode_index=cat(
            [np.full(e.n_steps, i, dtype=np.int32) for i, e in enumerate(episodes)], np.int32
        ),
        episode_ids=ids,
        parts=summary,
    )

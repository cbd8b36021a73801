"""Row views and filters: what listing the store returns without reading any blob."""

from __future__ import annotations

import sqlite3
from dataclasses import asdict, dataclass
from typing import Any

from demos_store.episode import MODES, STATUSES

EPISODE_COLUMNS = (
    "id",
    "seq",
    "mode",
    "status",
    "scene_id",
    "fault_id",
    "operator",
    "input_device",
    "policy_version",
    "success",
    "return",
    "n_steps",
    "obs_dim",
    "act_dim",
    "duration",
    "created_at",
    "stored_at",
    "size",
    "checksum",
    "reviewer",
    "reviewed_at",
    "review_note",
    "source",
    "source_seq",
    "health",
)


@dataclass(frozen=True)
class EpisodeRecord:
    """An episode's metadata row: enough to list, filter and review without the arrays."""

    id: str
    seq: int
    mode: str
    status: str
    scene_id: str | None
    fault_id: str | None
    operator: str
    input_device: str
    policy_version: str | None
    success: bool
    return_: float
    n_steps: int
    obs_dim: int
    act_dim: int
    duration: float
    created_at: float
    stored_at: float
    size: int
    checksum: str
    reviewer: str | None
    reviewed_at: float | None
    review_note: str | None
    source: str | None
    source_seq: int | None
    health: str

    @classmethod
    def from_row(cls, row: sqlite3.Row | tuple) -> EpisodeRecord:
        values = dict(zip(EPISODE_COLUMNS, tuple(row), strict=True))
        values["return_"] = values.pop("return")
        values["success"] = bool(values["success"])
        return cls(**values)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict; ``return_`` is spelled ``return`` as in the episode metadata."""
        out = asdict(self)
        out["return"] = out.pop("return_")
        return out


@dataclass(frozen=True)
class EpisodeFilter:
    """Which episodes to pick. Every field left at None matches everything.

    ``has_fault`` selects episodes attached to any fault (True) or to none (False);
    ``since``/``until`` bound ``created_at`` (unix seconds, inclusive/exclusive).
    """

    mode: str | None = None
    status: str | None = None
    fault_id: str | None = None
    has_fault: bool | None = None
    operator: str | None = None
    scene_id: str | None = None
    input_device: str | None = None
    policy_version: str | None = None
    since: float | None = None
    until: float | None = None

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r} is not one of {list(MODES)}")
        if self.status is not None and self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} is not one of {list(STATUSES)}")

    def where(self) -> tuple[str, list[Any]]:
        """SQL condition over the ``episodes`` table (aliased ``e``) and its parameters."""
        clauses, params = ["1"], []
        for column in ("mode", "status", "operator", "scene_id", "input_device", "policy_version"):
            value = getattr(self, column)
            if value is not None:
                clauses.append(f"e.{column} = ?")
                params.append(value)
        attached = "EXISTS (SELECT 1 FROM fault_demos d WHERE d.episode_id = e.id{})"
        if self.fault_id is not None:
            clauses.append(f"(e.fault_id = ? OR {attached.format(' AND d.fault_id = ?')})")
            params += [self.fault_id, self.fault_id]
        if self.has_fault is True:
            clauses.append(f"(e.fault_id IS NOT NULL OR {attached.format('')})")
        elif self.has_fault is False:
            clauses.append(f"(e.fault_id IS NULL AND NOT {attached.format('')})")
        if self.since is not None:
            clauses.append("e.created_at >= ?")
            params.append(float(self.since))
        if self.until is not None:
            clauses.append("e.created_at < ?")
            params.append(float(self.until))
        return " AND ".join(clauses), params

    def describe(self) -> str:
        """Short human text, used in error messages."""
        parts = [f"{k}={v}" for k, v in asdict(self).items() if v is not None]
        return ", ".join(parts) or "all episodes"

"""Store and session objects as the JSON shapes of docs/api.md."""

from __future__ import annotations

import time
from typing import Any

from demos_store import DemoStore, EpisodeRecord, Fault


def session_view(studio, session) -> dict[str, Any]:
    return {
        "id": session.id,
        "mode": session.mode,
        "operator": session.operator,
        "input_device": session.input_device,
        "fault_id": session.fault_id,
        "scene_id": session.scene_id,
        "viser_url": studio.viser_url(session.id),
        "xr_url": studio.xr_url(session.id),
        "state": session.state(),
        "clients": studio.tabs.clients(session.id),
        "close_with_tab": studio.tabs.watched(session.id),
        "fault_taken_over_by": session.fault_taken_over_by,
    }


def demo_view(record: EpisodeRecord) -> dict[str, Any]:
    out = record.as_dict()
    out["download_url"] = f"/api/demos/{record.id}/download"
    return out


def thumbnail_url(scene_id: str | None) -> str | None:
    return f"/api/scenes/{scene_id}/thumbnail.png" if scene_id else None


def fault_view(store: DemoStore, fault: Fault) -> dict[str, Any]:
    pending = store.count(fault_id=fault.id, status="pending") - store.count(
        fault_id=fault.id, status="pending", mode="rollout"
    )
    return {
        "id": fault.id,
        "status": fault.status,
        "created_at": fault.created_at,
        "age_s": max(0.0, time.time() - fault.created_at),
        "policy_version": fault.policy_version,
        "scene_id": fault.scene_id,
        "rollout_episode_id": fault.rollout_episode_id,
        "required_demos": fault.required_demos,
        "accepted_demos": fault.demos_accepted,
        "pending_demos": pending,
        "claimed_by": fault.claimed_by,
        "claim_expires_at": fault.lease_expires,
        "discard_reason": fault.discard_reason,
        "thumbnail_url": thumbnail_url(fault.scene_id),
    }


def scene_view(row: dict[str, Any]) -> dict[str, Any]:
    return {
        "scene_id": row["id"],
        "meta": row.get("meta", {}),
        "created_at": row.get("created_at"),
        "thumbnail_url": thumbnail_url(row["id"]),
    }

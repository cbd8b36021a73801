"""How the experiment labels what it records: scripted demos and policy rollouts.

`twin.rollout.record` gives the arrays of one episode (a `Rollout`);
`demos_store.rollouts.episode_from_rollout` is the one Rollout → Episode path (the pairing
rule holds there: row t of `observations` is the observation the action of step t was taken
in). This module only names who recorded an episode, never guessed: simulated operators are
labelled as such (`SIM_OPERATOR`, input device `SCRIPTED`), so a scripted demo is never
mistaken for a person's.
"""

from __future__ import annotations

from typing import Any

from demos_store import Episode
from demos_store.rollouts import (
    POLICY_DEVICE,
    POLICY_OPERATOR,
    RolloutLike,
    episode_from_rollout,
    scene_meta,
)
from trainer.demos import DEMO, ROBOT

SIM_OPERATOR = "sim-demonstrator"  # the scripted demonstrator standing in for an operator
SCRIPTED = "scripted"  # its input device

__all__ = [
    "DEMO",
    "POLICY_DEVICE",
    "POLICY_OPERATOR",
    "ROBOT",
    "SCRIPTED",
    "SIM_OPERATOR",
    "demo_episode",
    "episode_from_rollout",
    "put_snapshot",
    "rollout_episode",
]


def demo_episode(rollout: RolloutLike, *, mode: str = "vr", **meta: Any) -> Episode:
    """A scripted demonstration, labelled as a simulated operator (never as a person)."""
    meta.setdefault("operator", SIM_OPERATOR)
    meta.setdefault("input_device", SCRIPTED)
    return episode_from_rollout(rollout, mode=mode, **meta)


def rollout_episode(rollout: RolloutLike, *, policy_version: str, **meta: Any) -> Episode:
    """An autonomous policy rollout (e.g. the failing grasp of a fault), labelled robot."""
    meta.setdefault("operator", POLICY_OPERATOR)
    meta.setdefault("input_device", POLICY_DEVICE)
    return episode_from_rollout(rollout, mode="rollout", policy_version=policy_version, **meta)


def put_snapshot(store: Any, snapshot: Any, scene_id: str | None = None, **meta: Any) -> str:
    """Keep a twin `Snapshot` as a store scene (its `to_bytes()`); returns the scene id."""
    return store.put_scene(snapshot.to_bytes(), scene_meta(snapshot, **meta), scene_id=scene_id)

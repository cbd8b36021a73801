"""What a fresh data directory gets on the studio's first start: a VR scene and one fault.

The example fault is a real failed grasp from the twin, not a mock-up: a naive policy (move
over the target, then straight down, whatever the gripper's yaw) runs until it collides; the
scene it started from is stored as a snapshot, its rollout as a ``rollout`` episode, and the
fault is reported with both, so a newcomer can claim it and record clearance demos at once.
The fault's snapshot is what the twin's depth camera saw of that scene (point cloud and pose
estimates from `twin.perception`), so its AV session shows the fused view like a real fault.
Seeding happens once per data directory (a ``.seeded`` marker), and never into a store that
already holds anything; a seeding killed half way is completed on the next start (see
`seed_defaults`).
"""

from __future__ import annotations

import contextlib
import functools
import json
import time
from pathlib import Path

import numpy as np

from demos_store import LABELS, NotFoundError
from demos_store.atomic import write_atomic
from demos_store.rollouts import report_fault
from twin.perception.generate import snapshot_from_env
from twin.rollout import Rollout, record
from twin.snapshot import Snapshot

DEFAULT_SCENE_ID = "default-vr"
EXAMPLE_POLICY = "example-naive-descent"
MARKER = ".seeded"  # seeding finished
SEEDING = ".seeding"  # seeding begun: a start that finds only this one completes it
EXAMPLE_FAULT_ID = "example-fault"
EXAMPLE_SCENE_ID = "example-fault-scene"
EXAMPLE_ROLLOUT_ID = "example-rollout"


def naive_descent(env, obs: np.ndarray) -> np.ndarray:
    """Hover over the target's estimated position, then go straight down (no turning)."""
    tcp, target = obs[0:3], obs[9:12]
    action = np.zeros(6, dtype=np.float32)
    lateral = (target[:2] - tcp[:2]) / env.config.max_translation
    if np.linalg.norm(target[:2] - tcp[:2]) > 0.004:
        action[:2] = np.clip(lateral, -1, 1)
    else:
        action[2] = -1.0
    return action


def _keep_snapshot(env, into: list[Snapshot]) -> None:
    """The env's scene at reset, kept for a fault (the rollout's on_reset)."""
    into.append(env.unwrapped.snapshot())


def failed_grasp(env, seeds=range(40)) -> tuple[Snapshot, Rollout] | None:
    """(start snapshot, rollout) of the first naive rollout that ends in a collision."""
    for seed in seeds:
        start: list[Snapshot] = []
        rollout = record(
            env, lambda obs: naive_descent(env, obs), seed=seed,
            on_reset=functools.partial(_keep_snapshot, env, start),
            label=LABELS["robot"], source="policy",
        )  # fmt: skip
        if rollout.collision is not None:
            return start[0], rollout
    return None


def seed_defaults(studio) -> dict[str, str]:
    """Store the default VR scene and the example fault unless this data dir has data.

    Crash-safe: `.seeding` is written before the first store write and `.seeded` after the
    last, and each piece has a fixed id; a start that finds `.seeding` (a seeding killed half
    way) completes what is missing instead of taking the store for a used one.
    """
    store, done, begun = studio.store, studio.data_dir / MARKER, studio.data_dir / SEEDING
    if done.exists():
        return {}
    if not begun.exists():
        scenes = [scene["id"] for scene in store.list_scenes()]
        if scenes not in ([], [DEFAULT_SCENE_ID]) or store.count() or store.faults.list():
            return {}  # a store someone already uses: never seeded into
        # (only the default scene: what a seeding of an older build left when it was killed)
        _write_marker(begun, {"started_at": time.time()})
    env = studio.make_env()
    try:
        made = {"scene_id": _default_scene(store, env)}
        made.update(_example_fault(store, env))
    finally:
        env.close()
    _write_marker(done, {"seeded_at": time.time(), **made})
    begun.unlink(missing_ok=True)
    return made


def _write_marker(path: Path, value: dict) -> None:
    write_atomic(path, json.dumps(value) + "\n")


def _default_scene(store, env) -> str:
    if store.has_scene(DEFAULT_SCENE_ID):  # a resumed seeding: it is there already
        return DEFAULT_SCENE_ID
    env.reset(seed=0)
    return store.put_scene(
        env.snapshot().to_bytes(),
        {"source": "twin", "name": "default VR scene", "target": int(env.target)},
        scene_id=DEFAULT_SCENE_ID,
    )


def _example_fault(store, env) -> dict[str, str]:
    """The example fault with its scene and rollout (or what a resumed seeding finds)."""
    with contextlib.suppress(NotFoundError):
        fault = store.faults.get(EXAMPLE_FAULT_ID)
        return {
            "fault_id": fault.id,
            "fault_scene_id": fault.scene_id or "",
            "rollout_episode_id": fault.rollout_episode_id or "",
        }
    found = failed_grasp(env)
    if found is None:
        return {}
    start, rollout = found
    start.restore(env)  # the scene the rollout failed in, now seen by the twin's camera
    start = snapshot_from_env(env)
    if store.has(EXAMPLE_ROLLOUT_ID):  # a killed seeding's rollout, no fault's yet
        store.delete(EXAMPLE_ROLLOUT_ID)
    fault = report_fault(
        store,
        rollout,
        start,
        policy_version=EXAMPLE_POLICY,
        fault_id=EXAMPLE_FAULT_ID,
        scene_id=EXAMPLE_SCENE_ID,
        episode_id=EXAMPLE_ROLLOUT_ID,
        scene_extra={"name": "example fault: naive descent collided"},
        episode_extra={"example": True},
        fault_meta={"example": True},
        on_scene_conflict="new_id",  # a killed seeding's own scene, not quite these bytes
    )
    return {
        "fault_id": fault.id,
        "fault_scene_id": fault.scene_id or "",
        "rollout_episode_id": fault.rollout_episode_id or "",
    }

"""What a fresh data directory gets on the studio's first start: a VR scene and one fault.

The example fault is a real failed grasp from the twin, not a mock-up: a naive policy (move
over the target, then straight down, whatever the gripper's yaw) runs until it collides; the
scene it started from is stored as a snapshot, its rollout as a ``rollout`` episode, and the
fault is reported with both, so a newcomer can claim it and record clearance demos at once.
The fault's snapshot is what the twin's depth camera saw of that scene (point cloud and pose
estimates from `twin.perception`), so its AV session shows the fused view like a real fault.
Seeding happens once per data directory (a ``.seeded`` marker), and never into a store that
already holds anything.
"""

from __future__ import annotations

import json
import time

import numpy as np

from server.recorder import record_policy_episode
from twin.perception.generate import snapshot_from_env

DEFAULT_SCENE_ID = "default-vr"
EXAMPLE_POLICY = "example-naive-descent"
MARKER = ".seeded"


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


def failed_grasp(env, seeds=range(40)):
    """(start snapshot, recorder) of the first naive rollout that ends in a collision."""
    for seed in seeds:
        start, recorder = record_policy_episode(env, lambda obs: naive_descent(env, obs), seed=seed)
        if recorder.collision is not None:
            return start, recorder
    return None


def seed_defaults(studio) -> dict[str, str]:
    """Store the default VR scene and the example fault unless this data dir has data."""
    store, marker = studio.store, studio.data_dir / MARKER
    if marker.exists() or store.list_scenes() or store.count() or store.faults.list():
        return {}
    env = studio.make_env()
    try:
        env.reset(seed=0)
        made = {
            "scene_id": store.put_scene(
                env.snapshot().to_bytes(),
                {"source": "twin", "name": "default VR scene", "target": int(env.target)},
                scene_id=DEFAULT_SCENE_ID,
            )
        }
        found = failed_grasp(env)
        if found is not None:
            start, recorder = found
            start.restore(env)  # the scene the rollout failed in, now seen by the twin's camera
            start = snapshot_from_env(env)
            scene_id = store.put_scene(
                start.to_bytes(),
                {
                    "source": "twin",
                    "name": "example fault: naive descent collided",
                    "target": int(start.target),
                    "fill_seed": int(start.fill_seed),
                    "n_points": len(start.arrays["cloud"]),
                    "n_estimates": len(start.meta["perception"]["estimates"]),
                },
            )
            episode = recorder.episode(
                mode="rollout",
                operator="policy",
                input_device="policy",
                scene_id=scene_id,
                fault_id=None,
                control_dt=env.control_dt,
                policy_version=EXAMPLE_POLICY,
                extra={"example": True},
            )
            store.put(episode)
            fault = store.faults.report(
                scene_id=scene_id,
                policy_version=EXAMPLE_POLICY,
                rollout_episode_id=episode.id,
                required_demos=10,
                meta={"example": True, "collision": recorder.collision, "steps": recorder.steps},
            )
            made.update(fault_id=fault.id, fault_scene_id=scene_id, rollout_episode_id=episode.id)
    finally:
        env.close()
    marker.write_text(json.dumps({"seeded_at": time.time(), **made}) + "\n")
    return made

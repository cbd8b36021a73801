"""The experiment's fault search reports every failed grasp through `report_fault`, once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demos_store import DemoStore
from trainer.collect import search_faults

twin = pytest.importorskip("twin")


class Descend:
    """A 'model' in SB3's predict shape that goes straight down: it collides, never grasps."""

    def predict(self, obs, deterministic=True):
        return np.array([0, 0, -1, 0, 0, 0], np.float32), None


def test_failed_grasps_become_scene_rollout_and_fault_and_a_rerun_adds_nothing(tmp_path: Path):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    with DemoStore(tmp_path / "data") as store:
        found = search_faults(store, Descend(), env, policy_version="descend-1", wanted=2,
                              budget=4, demos_per_fault=3)  # fmt: skip
        assert found["found"] == 2 and not found["short"]
        for fault_id, seed in zip(found["faults"], found["seeds"], strict=True):
            fault = store.faults.get(fault_id)
            assert (fault.scene_id, fault.rollout_episode_id) == (
                f"scene-{seed}",
                f"rollout-{seed}",
            )
            assert fault.required_demos == 3 and fault.meta["seed"] == seed
            assert fault.meta["collision"] is not None and fault.meta["length"] > 0
            _, meta = store.get_scene(fault.scene_id)
            assert meta["fault"] is True and meta["seed"] == seed and meta["source"] == "twin"
            rollout = store.get(fault.rollout_episode_id)
            assert (rollout.mode, rollout.operator, rollout.policy_version) == (
                "rollout", "policy", "descend-1",
            )  # fmt: skip
            assert np.all(rollout.labels == 0) and rollout.extra["seed"] == seed
        counts = (store.count(), len(store.list_scenes()), len(store.faults.list()))
        again = search_faults(store, Descend(), env, policy_version="descend-1", wanted=2,
                              budget=4, demos_per_fault=3)  # fmt: skip
        assert again["faults"] == found["faults"]
        assert (store.count(), len(store.list_scenes()), len(store.faults.list())) == counts

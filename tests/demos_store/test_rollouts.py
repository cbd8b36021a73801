"""The one Rollout → Episode path and the one failed rollout → scene + episode + fault."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demos_store import LABELS, ConflictError, DemoStore, InvalidTransitionError, decode, encode
from demos_store.rollouts import episode_from_rollout, report_fault

twin = pytest.importorskip("twin")
from twin.rollout import RolloutBuilder, record  # noqa: E402


def descend(obs: np.ndarray) -> np.ndarray:
    """Straight down where it is: ends in a collision (or the floor) within 200 steps."""
    return np.array([0, 0, -1, 0, 0, 0], np.float32)


@pytest.fixture(scope="module")
def failed():
    """(start snapshot, rollout) of a real MuJoCo episode that ends in a collision."""
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    start = []
    rollout = record(env, descend, seed=1, on_reset=lambda: start.append(env.snapshot()),
                     label=LABELS["robot"], source="policy")  # fmt: skip
    assert rollout.collision is not None and not rollout.success
    return start[0], rollout


@pytest.fixture
def store(tmp_path: Path):
    with DemoStore(tmp_path / "data") as s:
        yield s


def test_a_failed_rollout_becomes_scene_episode_and_fault(store, failed):
    snapshot, rollout = failed
    fault = report_fault(store, rollout, snapshot, policy_version="ppo-1", fault_id="f-1",
                         scene_id="scene-1", episode_id="rollout-1", required_demos=3,
                         scene_extra={"seed": 1}, episode_extra={"seed": 1},
                         fault_meta={"source": "test"})  # fmt: skip
    assert (fault.id, fault.scene_id, fault.rollout_episode_id) == ("f-1", "scene-1", "rollout-1")
    assert fault.required_demos == 3 and fault.status == "open"
    assert fault.meta == {
        "collision": rollout.collision,
        "length": rollout.length,
        "source": "test",
    }
    blob, meta = store.get_scene("scene-1")
    assert blob == snapshot.to_bytes()
    assert meta["fault"] is True and meta["seed"] == 1 and meta["target"] == snapshot.target
    episode = store.get("rollout-1")
    assert (episode.mode, episode.operator, episode.input_device) == ("rollout", "policy", "policy")
    assert episode.fault_id is None and episode.scene_id == "scene-1" and not episode.success
    assert np.all(episode.labels == LABELS["robot"]) and episode.policy_version == "ppo-1"
    assert episode.extra["step_sources"] == ["policy"] * rollout.length
    assert episode.extra["collision"] == rollout.collision and episode.extra["seed"] == 1
    with pytest.raises(InvalidTransitionError):  # a fault is reported once
        report_fault(store, rollout, snapshot, policy_version="ppo-1", fault_id="f-1")


def test_a_report_cut_short_is_completed_with_the_same_ids(store, failed):
    snapshot, rollout = failed
    store.put_scene(snapshot.to_bytes(), {"source": "twin"}, scene_id="scene-2")
    first = episode_from_rollout(rollout, mode="rollout", episode_id="rollout-2")
    store.put(first)  # the crash came before the fault
    fault = report_fault(store, rollout, snapshot, policy_version="ppo-1", fault_id="f-2",
                         scene_id="scene-2", episode_id="rollout-2")  # fmt: skip
    assert fault.rollout_episode_id == "rollout-2" and store.count() == 1


def test_a_scene_id_holding_other_bytes_raises_or_gets_a_new_id(store, failed):
    snapshot, rollout = failed
    store.put_scene(b"other bytes", {"source": "elsewhere"}, scene_id="taken")
    with pytest.raises(ConflictError):
        report_fault(store, rollout, snapshot, policy_version="p", scene_id="taken")
    fault = report_fault(store, rollout, snapshot, policy_version="p", scene_id="taken",
                         on_scene_conflict="new_id")  # fmt: skip
    assert fault.scene_id != "taken" and store.get_scene(fault.scene_id)[0] == snapshot.to_bytes()


def test_per_step_labels_and_sources_survive_the_wire(failed):
    _, rollout = failed
    builder = RolloutBuilder(rollout.observations[0], rollout.mj_state[0])
    for t in range(3):
        builder.add(rollout.actions[t], rollout.observations[t + 1], float(rollout.rewards[t]),
                    False, False, {}, rollout.mj_state[t + 1], latency=0.01,
                    label=[-1, 1, 1][t], source=["keyboard", "webxr", "webxr"][t])  # fmt: skip
    episode = episode_from_rollout(builder.rollout(0.04), mode="av", operator="ann")
    back = decode(encode(episode))
    assert back.labels.tolist() == [-1, 1, 1]
    assert back.extra["input_sources"] == {"keyboard": 1, "webxr": 2}
    assert np.array_equal(back.mj_state, rollout.mj_state[:3])  # the state each action was taken in
    assert np.array_equal(back.observations, rollout.observations[:4])

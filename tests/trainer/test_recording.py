"""Twin rollouts become store episodes: arrays survive the wire format, pairing survives too."""

from __future__ import annotations

import numpy as np
import pytest

from demos_store import DemoStore, decode, encode
from trainer.recording import (
    DEMO,
    ROBOT,
    SIM_OPERATOR,
    demo_episode,
    episode_from_rollout,
    put_snapshot,
    rollout_episode,
)

twin = pytest.importorskip("twin")
from twin.demonstrator import ScriptedDemonstrator  # noqa: E402
from twin.rollout import record  # noqa: E402
from twin.snapshot import Snapshot  # noqa: E402

ARRAYS = ("observations", "actions", "rewards", "terminations", "truncations", "mj_state")


@pytest.fixture(scope="module")
def env():
    return twin.BinPickingEnv(pool_size=2, fill_cache_dir=None)


@pytest.fixture(scope="module")
def demo(env):
    """(start snapshot, rollout) of one scripted demonstration."""
    demonstrator = ScriptedDemonstrator(env, seed=3)
    start = []

    def on_reset():
        start.append(env.snapshot())
        demonstrator.reset()

    rollout = record(env, demonstrator.act, seed=5, on_reset=on_reset)
    return start[0], rollout


def test_round_trip_through_the_wire_format_keeps_every_array(demo):
    _, rollout = demo
    episode = demo_episode(rollout, scene_id="scene-5", extra={"seed": 5})
    back = decode(encode(episode))
    for name in ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(rollout, name)), name
    assert np.array_equal(back.wall_time, rollout.wall_time)
    assert np.array_equal(back.input_latency, rollout.input_latency)
    assert back == episode
    assert back.success is rollout.success is True
    assert back.return_ == pytest.approx(rollout.episode_return)
    assert back.extra == {"collision": None, "control_dt": rollout.control_dt, "seed": 5}


def test_row_t_holds_the_action_taken_in_observation_t(env, demo):
    """Replaying the decoded actions from the start scene gives the decoded observations."""
    snapshot, rollout = demo
    back = decode(encode(demo_episode(rollout)))
    obs, _ = env.reset(options={"snapshot": Snapshot.from_bytes(snapshot.to_bytes())})
    assert np.array_equal(obs, back.observations[0])
    for t, action in enumerate(back.actions):
        assert np.array_equal(env.replay_state(), back.mj_state[t])
        obs, reward, terminated, truncated, _ = env.step(action)
        assert np.array_equal(obs, back.observations[t + 1])
        assert reward == back.rewards[t]
        assert (terminated, truncated) == (back.terminations[t], back.truncations[t])
    assert back.terminations[-1] or back.truncations[-1]


def test_who_recorded_it_is_labelled_never_guessed(demo):
    _, rollout = demo
    vr = demo_episode(rollout)
    assert (vr.mode, vr.operator, vr.input_device) == ("vr", SIM_OPERATOR, "scripted")
    assert np.all(vr.labels == DEMO)
    av = demo_episode(rollout, mode="av", fault_id="fault-1", status="accepted")
    assert (av.mode, av.fault_id, av.status) == ("av", "fault-1", "accepted")
    robot = rollout_episode(rollout, policy_version="rl/seed-0@abc")
    assert (robot.mode, robot.operator, robot.policy_version) == (
        "rollout",
        "policy",
        "rl/seed-0@abc",
    )
    assert np.all(robot.labels == ROBOT)
    labels = np.where(np.arange(rollout.length) < 3, -10, 1)
    mixed = episode_from_rollout(rollout, mode="av", operator="ann", labels=labels)
    assert np.array_equal(mixed.labels, labels) and mixed.operator == "ann"


def test_a_rollout_without_its_last_observation_is_refused(demo):
    _, rollout = demo
    from dataclasses import replace

    cut = replace(rollout, observations=rollout.observations[:-1])
    with pytest.raises(ValueError, match="one more"):
        episode_from_rollout(cut, mode="vr")


def test_store_keeps_the_episode_and_the_scene_it_started_in(tmp_path, env, demo):
    snapshot, rollout = demo
    with DemoStore(tmp_path / "data", durable=False) as store:
        scene = put_snapshot(store, snapshot, scene_id="scene-5", seed=5)
        episode = demo_episode(rollout, scene_id=scene)
        assert store.put(episode)
        assert store.get(episode.id) == episode
        blob, meta = store.get_scene(scene)
        assert meta["seed"] == 5 and meta["target"] == snapshot.target
        obs, _ = env.reset(options={"snapshot": Snapshot.from_bytes(blob)})
        assert np.array_equal(obs, episode.observations[0])

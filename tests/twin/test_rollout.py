"""One episode runner: `record` on `RolloutBuilder`, the pairing rule, stop, labels, sources."""

from __future__ import annotations

import numpy as np

import twin
from twin.rollout import RolloutBuilder, record


def test_row_t_is_the_observation_and_state_action_t_was_taken_in():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    seen = []

    def act(obs):
        seen.append((obs.copy(), env.replay_state()))
        return np.array([0.2, 0.0, -0.5, 0.0, 0.0, 0.1], np.float32)

    rollout = record(env, act, seed=2, label=0, source="policy")
    assert len(rollout.observations) == rollout.length + 1 == len(seen) + 1
    for t, (obs, state) in enumerate(seen):
        assert np.array_equal(rollout.observations[t], obs)
        assert np.array_equal(rollout.mj_state[t], state)
    assert rollout.terminations[-1] or rollout.truncations[-1]
    assert not rollout.terminations[:-1].any() and not rollout.stopped
    assert rollout.labels.tolist() == [0] * rollout.length
    assert rollout.sources == ["policy"] * rollout.length


def test_stop_ends_a_recording_early_and_says_so():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    steps = []
    rollout = record(env, lambda obs: np.zeros(6, np.float32), seed=0,
                     stop=lambda: steps.append(1) or len(steps) >= 3)  # fmt: skip
    assert rollout.stopped and rollout.length == 3 and rollout.labels is None


def test_labels_and_sources_only_when_every_step_has_one():
    obs, state = np.zeros(69, np.float32), np.zeros(7)
    builder = RolloutBuilder(obs, state)
    builder.add(np.zeros(6), obs, 1.0, False, False, {}, state, latency=-1.0, label=1)
    builder.add(np.zeros(6), obs, 0.5, True, False, {"is_success": True}, state, latency=0.1)
    rollout = builder.rollout(0.04)
    assert rollout.labels is None and rollout.sources is None
    assert rollout.input_latency.tolist()[0] == 0.0  # a clock step back is no negative latency
    assert rollout.success and rollout.episode_return == 1.5 and builder.returns == 1.5


def test_truncate_keeps_the_first_steps_as_if_the_rest_never_happened():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    obs, _ = env.reset(seed=4)
    full, short = RolloutBuilder(obs, env.replay_state()), RolloutBuilder(obs, env.replay_state())
    action = np.array([0.1, 0.2, 0.1, 0.0, 0.0, 0.1], np.float32)
    for t in range(6):
        step = env.step(action)
        for builder in (full, short) if t < 4 else (full,):
            builder.add(action, step[0], step[1], step[2], step[3], step[4],
                        env.replay_state(), latency=0.0, label=-1, source="keyboard",
                        wall_time=float(t))  # fmt: skip
    full.truncate(4)
    a, b = full.rollout(0.04), short.rollout(0.04)
    for name in ("observations", "actions", "rewards", "mj_state", "wall_time", "labels"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.sources == b.sources and full._state.tolist() == short._state.tolist()
    full.truncate(0)
    assert full.steps == 0 and len(full.rollout(0.04).observations) == 1

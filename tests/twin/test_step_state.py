"""Undo inside an episode: a restored step state gives the same observation and the same steps.

Real envs (v1 and v2, real MuJoCo): step, capture before every step, go back, step again.
"""

from __future__ import annotations

import numpy as np
import pytest

import twin
from twin.step_state import StepStateError, capture, restore

ACTIONS = [
    np.array([0.4, -0.2, 0.3, 0.0, 0.1, -0.2], dtype=np.float32),
    np.array([-0.3, 0.5, 0.2, 0.2, 0.0, 0.3], dtype=np.float32),
    np.array([0.1, 0.1, -0.2, -0.1, -0.2, 0.0], dtype=np.float32),
] * 4


def _run(env, actions):
    """Step `actions`; the state before each step and what each step gave."""
    states, results = [], []
    for action in actions:
        states.append(capture(env))
        obs, reward, terminated, truncated, info = env.step(action)
        results.append((obs, reward, terminated, truncated, info["distance"]))
        assert not (terminated or truncated)  # the moves stay clear of parts and walls
    return states, results


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_restore_goes_back_exactly_and_the_same_steps_follow(version):
    cls = twin.BinPickingEnv if version == "v1" else twin.BinPickingEnvV2
    env = cls(fill_cache_dir=None, pool_size=2)
    first, _ = env.reset(seed=5)
    states, results = _run(env, ACTIONS)
    back = 7
    obs = restore(env, states[-back])
    assert np.array_equal(obs, results[-back - 1][0])  # the observation before that step
    now = env.snapshot()
    assert now.step == len(ACTIONS) - back
    assert np.array_equal(now.tcp_position, np.asarray(states[-back].position))
    assert np.array_equal(now.mj_state, states[-back].mj_state)
    _, again = _run(env, ACTIONS[-back:])
    for (o1, r1, *_), (o2, r2, *_) in zip(results[-back:], again, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2  # to the bit: undo then redo is a no-op

    assert np.array_equal(restore(env, states[0]), first)  # back to the start


def test_a_state_of_another_model_is_refused():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    small = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, parts="shifting_rod:1")
    env.reset(seed=1)
    small.reset(seed=1)
    with pytest.raises(StepStateError, match="does not fit"):
        restore(env, capture(small))

"""The reference controllers act on the observation alone and grasp in the real twin."""

import numpy as np
import pytest

import twin
from twin.controllers import LineUpController, LungeController


def _obs(goal=(0.0, 0.0, 0.0), turn=(0.0, 0.0, 0.0), pregrasp=(0.0, 0.0, 0.0), elapsed=0.1):
    obs = np.zeros(69, np.float32)
    obs[18:21], obs[21:24], obs[60:63] = goal, turn, pregrasp
    obs[24], obs[25] = np.linalg.norm(goal), np.linalg.norm(turn)
    obs[31] = elapsed
    return obs


def test_lunge_goes_straight_at_the_goal_without_overshooting():
    lunge = LungeController()
    far = lunge.act(_obs(goal=(0.03, -0.04, 0.0), turn=(0.0, 0.0, 0.5)))
    assert np.allclose(far, [0.6, -0.8, 0.0, 0.0, 0.0, 1.0])
    near = lunge.act(_obs(goal=(0.004, 0.0, -0.002), turn=(0.02, 0.0, 0.0)))
    assert np.allclose(near, [0.4, 0.0, -0.2, 0.2, 0.0, 0.0])


def test_line_up_goes_to_the_pregrasp_point_first_then_along_the_approach():
    ctrl = LineUpController()
    obs = _obs(goal=(0.0, 0.0, -0.15), pregrasp=(0.05, 0.0, -0.05), turn=(0.0, 0.0, 0.2))
    first = ctrl.act(obs)
    assert first[0] > 0 and first[2] < 0 and not ctrl.lined_up  # towards the pre-grasp point
    at_pre = _obs(goal=(0.0, 0.0, -0.1), pregrasp=(0.001, 0.0, 0.0))
    assert np.allclose(ctrl.act(at_pre)[:3], [0.0, 0.0, -1.0]) and ctrl.lined_up
    assert np.allclose(ctrl.act(obs)[:3], [0.0, 0.0, -1.0])  # stays lined up in the episode
    ctrl.act(_obs(goal=(0.0, 0.0, -0.15), pregrasp=(0.05, 0.0, -0.05), elapsed=0.0))
    assert not ctrl.lined_up  # a new episode starts over


@pytest.mark.parametrize(
    ("env_cls", "at_least"), [(twin.BinPickingEnv, 7), (twin.BinPickingEnvV2, 4)]
)
def test_line_up_grasps_in_the_twin_and_lunge_acts_in_the_space(env_cls, at_least):
    """bench/controllers.py: line-up 99 % in v1, ~75 % in v2 (200 scenes); 8 here."""
    env = env_cls(fill_cache_dir=None, pool_size=1)
    line_up, lunge = LineUpController(), LungeController()
    successes = 0
    for seed in range(3_000_000, 3_000_008):
        obs, _ = env.reset(seed=seed, options={"fresh_fill": True})
        done = False
        while not done:
            assert env.action_space.contains(lunge.act(obs))
            obs, _, terminated, truncated, info = env.step(line_up.act(obs))
            done = terminated or truncated
        successes += info["is_success"]
    assert successes >= at_least, f"line-up grasped {successes}/8 in {env_cls.__name__}"

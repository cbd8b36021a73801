"""The v2 grasp choice: the env's goal when it holds, another allowed grasp when it does not,
and a final step that lands at the chosen depth (never at the window's shallow edge)."""

import numpy as np
import pytest

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.held_grasp import HeldGraspChooser
from twin.rotations import quat_to_mat


@pytest.fixture(scope="module")
def env_v2():
    return twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=1)


def _episode(env, demo):
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(demo.act())
        done = terminated or truncated
    return info


def test_the_env_goal_is_kept_when_it_is_free_and_holds(env_v2):
    env_v2.reset(seed=3_000_000, options={"fresh_fill": True})
    demo = ScriptedDemonstrator(env_v2, seed=0)
    demo.reset()
    assert demo.chooser.choice == "goal" and demo.depth == env_v2.goal_depth
    info = _episode(env_v2, demo)
    assert info["is_success"] and info["depth"] == pytest.approx(demo.depth, abs=1e-6)


def test_a_goal_that_touches_a_neighbour_inside_the_window_is_replaced(env_v2):
    """Test scene 3,000,041: the fill planned the approach down to depth 0 only; deeper, the
    left finger meets a neighbouring rod (the old demonstrator collided there)."""
    env_v2.reset(seed=3_000_041, options={"fresh_fill": True})
    demo = ScriptedDemonstrator(env_v2, seed=0)
    fill, target = env_v2.fill, env_v2.target
    pos, rot = env_v2.target_pose()
    local = fill.grasp[target]
    goal_rot = rot @ quat_to_mat(local[3:])
    goal_pos = pos + rot @ local[:3]
    chooser = HeldGraspChooser(env_v2, demo.probe)
    chooser.probe.load(fill.qpos)
    assert not chooser.free(goal_pos, goal_rot, env_v2.goal_depth)
    demo.reset()
    assert demo.chooser.choice == "other"
    info = _episode(env_v2, demo)
    assert info["collision"] is None and info["is_success"]


def test_the_final_step_lands_at_the_chosen_depth(env_v2):
    demo = ScriptedDemonstrator(env_v2, seed=3)
    successes = 0
    for seed in range(3_000_001, 3_000_005):
        env_v2.reset(seed=seed, options={"fresh_fill": True})
        demo.reset()
        info = _episode(env_v2, demo)
        assert info["grasp_pose"], f"scene {seed}: no grasp pose ({info['collision']})"
        assert info["depth"] == pytest.approx(demo.depth, abs=1e-6)
        assert env_v2.grasp_depth[0] < demo.depth <= env_v2.grasp_depth[1]
        successes += info["is_success"]
    assert successes == 4


def test_v1_has_no_grasp_choice_and_keeps_its_plan():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    demo = ScriptedDemonstrator(env, seed=0)
    obs, _ = env.reset(seed=5)
    plan = demo.reset()
    assert demo.depth == 0.0 and demo.chooser.choice == ""
    goal = obs[0:3] + obs[18:21]  # the observation's goal: the fill's grasp, as estimated
    assert np.allclose(plan.position, goal, atol=0.01)

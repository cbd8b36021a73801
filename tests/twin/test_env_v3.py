"""Twin v3: the planner's goal is a grasp that holds, and the target is one it can lift.

The scenes are test scenes whose v2 goal is wrong in a known way (docs/twin.md, "The scripted
demonstrator in v2"): 3,000,041's planned grasp touches a neighbouring rod inside the grasp
window, 3,000,028's target has no allowed grasp that the lift check holds.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.grasping import CollisionProbe
from twin.held_grasp import HeldGraspChooser

GOAL_HOLDS = 3_000_000  # v2's goal is free and holds
GOAL_TOUCHES = 3_000_041  # v2's goal touches a neighbour inside the window
TARGET_UNLIFTABLE = 3_000_028  # v2's target: no allowed grasp holds


@pytest.fixture(scope="module")
def envs():
    return (
        twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=1),
        twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=1),
    )


def _reset(env, seed, **options):
    return env.reset(seed=seed, options={"fresh_fill": True, **options})[0]


def _demonstrate(env):
    demo = ScriptedDemonstrator(env, seed=0)
    demo.reset()
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(demo.act())
        done = terminated or truncated
    return demo, info


def test_v3_is_registered_with_v2s_spaces():
    v3 = gym.make(twin.ENV_ID_V3, fill_cache_dir=None, pool_size=2)
    assert isinstance(v3.unwrapped, twin.BinPickingEnvV3)
    assert (
        v3.observation_space
        == twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2).observation_space
    )
    gym_check_env(twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=2), skip_render_check=True)


def test_where_v2s_goal_holds_v3_is_the_same_episode(envs):
    v2, v3 = envs
    assert np.array_equal(_reset(v2, GOAL_HOLDS), _reset(v3, GOAL_HOLDS))
    assert v3.target == v2.target and v3.goal_depth == v2.goal_depth
    assert v3.held_goal is not None


def test_a_goal_that_touches_a_neighbour_is_replaced_by_one_that_holds(envs):
    v2, v3 = envs
    v2_obs = _reset(v2, GOAL_TOUCHES)
    obs = _reset(v3, GOAL_TOUCHES)
    assert v3.target == v2.target
    plan, depth = v3.held_goal
    chooser = HeldGraspChooser(v3, CollisionProbe(v3.scene))
    chooser.probe.load(v3.fill.qpos)
    assert chooser.free(plan.position, plan.rotation, depth)
    assert chooser.holds(plan.position, plan.rotation, depth)
    # the observation points at that grasp (through the pose estimate's small error)
    tcp, _ = v3.tcp_pose()
    goal = plan.position + plan.rotation[:, 2] * depth
    assert np.linalg.norm(tcp + obs[18:21] - goal) < 0.02
    assert np.linalg.norm(v2_obs[18:21] - obs[18:21]) > 0.003  # v2 pointed elsewhere
    demo, info = _demonstrate(v3)
    assert demo.chooser.choice == "goal" and info["is_success"]


def test_a_target_nothing_lifts_is_not_drawn(envs):
    v2, v3 = envs
    _reset(v2, TARGET_UNLIFTABLE)
    _reset(v3, TARGET_UNLIFTABLE)
    assert v3.target != v2.target and v3.held_goal is not None
    assert v3.fill.clearance[v3.target] > 0
    _, info = _demonstrate(v3)
    assert info["is_success"]


def test_an_asked_for_target_is_kept_even_when_nothing_lifts_it(envs):
    v2, v3 = envs
    _reset(v2, TARGET_UNLIFTABLE)
    _reset(v3, TARGET_UNLIFTABLE, target=v2.target)
    assert v3.target == v2.target and v3.held_goal is None
    assert v3.goal_depth == v2.goal_depth  # v2's goal then


def test_a_snapshot_restores_the_v3_goal(envs):
    _, v3 = envs
    first = _reset(v3, GOAL_TOUCHES)
    snapshot = v3.snapshot()
    _reset(v3, GOAL_HOLDS)
    restored, _ = v3.reset(options={"snapshot": snapshot})
    assert np.array_equal(first, restored)
    plan, _ = v3.held_goal
    fresh = twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=1)  # nothing kept yet
    again, _ = fresh.reset(options={"snapshot": snapshot})
    assert np.array_equal(first, again)
    assert np.allclose(fresh.held_goal[0].position, plan.position)


def test_pool_episodes_plan_each_goal_once():
    """Training draws pool fills again and again: their goals are planned on first use only."""
    env = twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=2)
    for index in (0, 1):
        env.reset(seed=index, options={"fill_index": index})
    planned = env.goal_lift_checks
    assert planned > 0
    for seed in range(2, 14):
        env.reset(seed=seed)
    assert env.goal_lift_checks == planned

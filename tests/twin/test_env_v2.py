"""Twin v2: a held grasp, collision along the motion, potential-based shaping."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.rotations import quat_to_mat

ZERO = np.zeros(6, np.float32)
HOLD_SEED = 1  # pool of 2, default rods: the target's planned grasp holds in the lift check


@pytest.fixture
def env():
    return twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2)


def planned(env):
    """The fill's collision-free plan for the target (TCP at the rod axis), true pose."""
    pos, rot = env.target_pose()
    local = env.fill.grasp[env.target]
    return pos + rot @ local[:3], rot @ quat_to_mat(local[3:])


def test_both_versions_registered():
    v1 = gym.make(twin.ENV_ID, fill_cache_dir=None, pool_size=2)
    v2 = gym.make(twin.ENV_ID_V2, fill_cache_dir=None, pool_size=2)
    assert type(v1.unwrapped) is twin.BinPickingEnv
    assert isinstance(v2.unwrapped, twin.BinPickingEnvV2)
    assert v2.observation_space == v1.observation_space
    for section in ("## Starting State", "## Arguments", "## Version history", "| 18-20 |"):
        assert section in twin.BinPickingEnvV2.__doc__


def test_checkers_pass_and_reset_reports_the_step_keys():
    gym_check_env(twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2), skip_render_check=True)
    sb3_check_env(twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2), warn=True)
    env = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2)
    _, reset_info = env.reset(seed=0)
    _, _, _, _, step_info = env.step(ZERO)
    assert set(reset_info) == set(step_info)


def test_an_episode_records_through_the_rollout_helper(env):
    from twin.rollout import record

    demo = ScriptedDemonstrator(env, seed=1)
    rollout = record(env, demo.act, seed=3, on_reset=demo.reset)
    assert rollout.length > 5 and rollout.actions.shape == (rollout.length, 6)


def test_fingertips_short_of_the_shaft_are_no_success(env):
    """v1's success (TCP within 10 mm of the axis) accepted tips 6 mm short of the axis."""
    v1 = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    for e in (v1, env):
        e.reset(seed=HOLD_SEED)
    pos, rot = planned(env)
    short = pos - rot[:, 2] * 0.006
    v1.place_tcp(short, rot)
    assert v1.step(ZERO)[4]["is_success"]
    env.place_tcp(short, rot)
    _, _, terminated, _, info = env.step(ZERO)
    assert not terminated and not info["is_success"] and not info["grasp_pose"]
    assert info["depth"] == pytest.approx(-0.006, abs=1e-6)
    # and the physics agrees: closing there does not hold the rod
    quat = np.array(env._q)
    verdict = env.lift_check.check(env.fill.qpos, env.fill.in_bin, env.target, short, quat)
    assert not verdict.held


def test_a_pose_that_holds_in_the_lift_check_is_a_success(env):
    env.reset(seed=HOLD_SEED)
    pos, rot = planned(env)
    env.place_tcp(pos + rot[:, 2] * env.goal_depth, rot)
    _, reward, terminated, truncated, info = env.step(ZERO)
    assert info["grasp_pose"] and terminated and not truncated
    assert info["is_success"] and info["lift"]["held"]
    assert info["lift"]["rise"] > 0.04 and info["lift"]["finger_contacts"] == 2
    terms = info["reward_terms"]
    assert terms["success"] == env.config.success_reward and terms["drop"] == 0.0
    assert reward == pytest.approx(sum(terms.values()))


def test_a_collision_mid_step_is_caught(env):
    """A 45 mm sideways step drives the left finger through the rod; both ends are free."""
    env.config = env.config.replace(max_translation=0.05)
    env.reset(seed=HOLD_SEED)
    pos, rot = planned(env)
    start = pos - rot[:, 0] * 0.045  # the rod just outside the left finger
    env.place_tcp(start, rot)
    assert env._collide() is None
    env.place_tcp(pos, rot)
    assert env._collide() is None  # the end pose: the rod between the pads, tips at its axis
    action = np.concatenate([rot[:, 0] * 0.9, np.zeros(3)]).astype(np.float32)
    v1 = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, max_translation=0.05)
    v1.reset(seed=HOLD_SEED)
    v1.place_tcp(start, rot)
    assert v1.step(action)[4]["collision"] is None  # v1 looks at the end pose only
    env.place_tcp(start, rot)
    _, _, terminated, _, info = env.step(action)
    assert info["collision"] == "target" and terminated and not info["is_success"]
    assert np.allclose(env.tcp_pose()[0], pos, atol=1e-9)
    assert info["reward_terms"]["collision"] == -env.config.collision_penalty


def _discounted_shaping(env, actor, gamma: float, after_reset=lambda: None):
    """(sum of gamma^t x shaping term, phi(s_0), steps, terminated) of one episode."""
    obs, _ = env.reset(seed=7)
    after_reset()
    phi0 = env._last_potential
    total, t, done = 0.0, 0, False
    while not done:
        obs, _, terminated, truncated, info = env.step(actor(obs))
        total += gamma**t * info["reward_terms"]["shaping"]
        t += 1
        done = terminated or truncated
    return total, phi0, t, terminated


@pytest.mark.parametrize("gamma", [0.99, 0.9])
def test_shaping_telescopes_to_the_discounted_potential(gamma):
    """sum_t gamma^t (gamma phi(s_t+1) - phi(s_t)) = gamma^T phi(s_T) - phi(s_0), phi = 0 at
    a terminal state: the demonstrator ends its episode, the zero action times out."""
    env = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2, gamma=gamma)
    scale = env.config.dense_scale
    demo = ScriptedDemonstrator(env, seed=0)
    total, phi0, steps, terminated = _discounted_shaping(env, demo.act, gamma, demo.reset)
    assert terminated and steps > 5 and phi0 < 0
    assert total == pytest.approx(-scale * phi0, rel=1e-9)

    env = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2, gamma=gamma, max_steps=12)
    total, phi0, steps, terminated = _discounted_shaping(env, lambda obs: ZERO, gamma)
    assert not terminated and steps == 12
    assert total == pytest.approx(scale * (gamma**steps * env._potential() - phi0), rel=1e-9)


def test_shaping_off_leaves_the_sparse_terms(env):
    env.set_dense_reward(False)
    env.reset(seed=HOLD_SEED)
    _, reward, _, _, info = env.step(np.array([0.0, 0.0, 0.5, 0, 0, 0], np.float32))
    assert reward == 0.0 and info["reward_terms"]["shaping"] == 0.0


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="gamma"):
        twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=1, gamma=1.5)
    with pytest.raises(ValueError, match="grasp_depth"):
        twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=1, grasp_depth=(0.01, 0.0))


def test_snapshot_restores_a_v2_episode(env):
    demo = ScriptedDemonstrator(env, seed=3)
    env.reset(seed=5)
    demo.reset()
    for _ in range(10):
        env.step(demo.act())
    snap = env.snapshot()
    actions = [demo.act() for _ in range(5)]
    first = [env.step(a)[1] for a in actions]
    env.reset(options={"snapshot": snap})
    assert [env.step(a)[1] for a in actions] == first


def test_the_sweep_misses_no_collision_that_fine_sub_steps_find(env):
    """Random full-size steps around the grasp: wherever 50 sub-step poses of the motion touch
    something, the sweep reports a collision (it bisects down to 0.5 mm)."""
    from twin.rotations import quat_axes, quat_mul, rotvec_quat

    env.reset(seed=HOLD_SEED)
    pos, rot = planned(env)
    rng = np.random.default_rng(0)
    found = caught = 0
    for _ in range(400):
        start = pos + rng.uniform(-0.03, 0.03, 3) - rot[:, 2] * rng.uniform(0.0, 0.03)
        env.place_tcp(start, rot)
        if env._collide() is not None:
            continue
        action = rng.uniform(-1, 1, 6)
        p0, q0 = list(env._p), list(env._q)
        _, _, _, _, info = env.step(action.astype(np.float32))
        p1, q1 = np.array(env._p), env._q
        turned = q1 != q0
        rotvec = np.clip(action[3:], -1, 1) * env.config.max_rotation if turned else np.zeros(3)
        touched = False
        for s in np.linspace(0.0, 1.0, 51)[1:]:
            q = quat_mul(rotvec_quat(*(rotvec * s)), q0)
            env._p, env._q, env._tcp_axes = list(np.array(p0) + s * (p1 - p0)), q, quat_axes(q)
            if env._collide() is not None:
                touched = True
                break
        found += touched
        caught += touched and info["collision"] is not None
    assert found >= 8, f"only {found} steps touched: the scene should put more into contact"
    assert caught == found, f"the sweep caught {caught} of {found} touching steps"


def test_a_collision_ends_the_potential_too(env):
    """phi = 0 at every terminal, not only at a success: the collision step's shaping is
    gamma * 0 - phi(s), so a crash keeps none of the approach's shaped return."""
    env.config = env.config.replace(max_translation=0.05)
    env.reset(seed=HOLD_SEED)
    pos, rot = planned(env)
    env.place_tcp(pos - rot[:, 0] * 0.045, rot)  # the mid-step collision's start
    phi = env._potential()
    assert phi < 0
    action = np.concatenate([rot[:, 0] * 0.9, np.zeros(3)]).astype(np.float32)
    _, _, terminated, _, info = env.step(action)
    assert terminated and info["collision"] == "target"
    assert info["reward_terms"]["shaping"] == pytest.approx(-env.config.dense_scale * phi)

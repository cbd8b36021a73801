import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.env import OBS_SIZE
from twin.grasping import CollisionProbe, plan_grasp
from twin.rotations import rot_about

DOWN = np.diag([1.0, -1.0, -1.0])
ZERO = np.zeros(6, np.float32)


def planned_grasp(env):
    e = env.unwrapped
    probe = CollisionProbe(e.scene)
    probe.load(e.fill.qpos)
    pos, rot = e.target_pose()
    plan = plan_grasp(probe, e.scene.specs[e.target].grasp, pos, rot, part=e.target)
    assert plan is not None
    return plan


def test_registered_and_spaces_documented():
    env = gym.make(twin.ENV_ID, fill_cache_dir=None, pool_size=2)
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    assert env.observation_space.shape == (OBS_SIZE,) == (69,)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert set(info) >= {"is_success", "collision", "distance"}
    for index in ("0-2", "24", "26-30", "32-59"):  # every block appears in the docstring table
        assert f"| {index} |" in twin.BinPickingEnv.__doc__


def test_checkers_pass():
    gym_check_env(twin.BinPickingEnv(fill_cache_dir=None, pool_size=2), skip_render_check=True)
    sb3_check_env(twin.BinPickingEnv(fill_cache_dir=None, pool_size=2), warn=True)


def test_placed_success_gives_reward_and_terminates(env):
    env.reset(seed=4)
    plan = planned_grasp(env)
    env.place_tcp(plan.pregrasp, plan.rotation)
    _, _, terminated, _, info = env.step(ZERO)
    assert not terminated and not info["is_success"]
    env.set_dense_reward(False)
    env.place_tcp(plan.position, plan.rotation)
    _, reward, terminated, truncated, info = env.step(ZERO)
    assert info["is_success"] and terminated and not truncated
    assert reward == pytest.approx(env.config.success_reward)
    assert info["distance"] < 0.01 and info["collision"] is None


def test_orientation_outside_tolerance_is_no_success(env):
    env.reset(seed=4)
    plan = planned_grasp(env)
    turned = rot_about(plan.rotation[:, 2], np.radians(25)) @ plan.rotation  # yaw off by 25°
    env.place_tcp(plan.position + plan.rotation[:, 2] * -0.03, turned)
    _, _, _, _, info = env.step(ZERO)
    assert not info["is_success"]
    assert info["angle_error"] == pytest.approx(np.radians(25), abs=0.02)


@pytest.mark.parametrize("where", ["wall", "floor"])
def test_collision_with_bin_ends_the_episode_with_a_penalty(sparse_env, where):
    env = sparse_env
    env.reset(seed=0)
    env.set_dense_reward(False)
    hx, hy = env.config.scene.carrier.half_inner
    rod = env.fill.qpos[env.target, :2]
    if where == "wall":
        corner = np.array([-hx, -hy]) if rod[0] > 0 else np.array([hx, hy])
        env.place_tcp([corner[0] * 0.97, corner[1] * 0.5, 0.06], DOWN)
    else:  # the emptiest floor spot, far from the single rod
        spot = np.array([-np.sign(rod[0]) * hx * 0.6, -np.sign(rod[1]) * hy * 0.6])
        env.place_tcp([spot[0], spot[1], -0.004], DOWN)
    _, reward, terminated, _, info = env.step(ZERO)
    assert info["collision"] == where and terminated and not info["is_success"]
    assert reward == -env.config.collision_penalty


def test_collision_with_another_part_and_with_the_target(env):
    env.reset(seed=2)
    env.set_dense_reward(False)
    others = [i for i in np.flatnonzero(env.fill.in_bin) if i != env.target]
    qpos = env.fill.qpos
    far = max(others, key=lambda i: np.linalg.norm(qpos[i, :3] - qpos[env.target, :3]))
    env.place_tcp(qpos[far, :3], DOWN)
    assert env.step(ZERO)[4]["collision"] == "part"
    env.reset(seed=2)
    plan = planned_grasp(env)
    across = rot_about(plan.rotation[:, 2], np.pi / 2) @ plan.rotation  # fingers along the rod
    env.place_tcp(plan.position, across)
    _, reward, terminated, _, info = env.step(ZERO)
    assert info["collision"] == "target" and terminated and reward < 0


def test_timeout_truncates(env):
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, max_steps=5)
    env.reset(seed=1)
    for t in range(5):
        _, reward, terminated, truncated, _ = env.step(ZERO)
        assert not terminated and truncated == (t == 4)
        assert reward == 0.0  # no motion, no shaping


def test_dense_shaping_rewards_approach_and_switches_off(env):
    env.reset(seed=3)
    demo = ScriptedDemonstrator(env, seed=0)
    demo.reset()
    shaped = [env.step(demo.act())[1] for _ in range(15)]
    assert sum(shaped) > 0.02  # moving towards the grasp is rewarded
    env.reset(seed=3)
    demo.reset()
    env.set_dense_reward(False)
    assert [env.step(demo.act())[1] for _ in range(15)] == [0.0] * 15
    vec = DummyVecEnv([lambda: twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)])
    vec.env_method("set_dense_reward", False)
    assert vec.get_attr("dense_reward") == [False]


def test_step_limits_and_workspace_are_respected(env):
    env.reset(seed=5)
    before, rot = env.tcp_pose()
    env.step(np.array([1, 1, 1, 0, 0, 0], np.float32))
    after, _ = env.tcp_pose()
    assert np.linalg.norm(after - before) == pytest.approx(env.config.max_translation)
    env.step(np.array([0, 0, 0, 0, 0, 1], np.float32))
    _, turned = env.tcp_pose()
    angle = np.arccos((np.trace(turned @ rot.T) - 1) / 2)
    assert angle == pytest.approx(env.config.max_rotation, abs=1e-6)
    for _ in range(100):
        env.step(np.array([1, 0, 1, 0, 0, 0], np.float32))
    pos, _ = env.tcp_pose()
    assert pos[0] <= env.config.scene.carrier.half_inner[0] + 1e-9 and pos[2] <= 0.35 + 1e-9


def test_single_axis_mode_applies_one_component():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2, action_mode="single_axis")
    env.reset(seed=0)
    before, rot = env.tcp_pose()
    env.step(np.array([0.3, -0.8, 0.5, 0.2, 0.1, 0.0], np.float32))
    after, rot_after = env.tcp_pose()
    assert np.allclose(after - before, [0, -0.8 * env.config.max_translation, 0])
    assert np.allclose(rot, rot_after)


def test_same_seed_same_episode():
    runs = []
    for _ in range(2):
        env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=4)
        obs, _ = env.reset(seed=42)
        rng = np.random.default_rng(0)
        trace = [obs]
        for _ in range(30):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 6))
            trace.append(np.append(obs, reward))
            if terminated or truncated:
                break
        runs.append(np.concatenate(trace))
    assert np.array_equal(*runs)
    other = twin.BinPickingEnv(fill_cache_dir=None, pool_size=4).reset(seed=43)[0]
    assert not np.array_equal(runs[0][:OBS_SIZE], other)


def test_vectorized_envs_run():
    vec = gym.make_vec(
        twin.ENV_ID, num_envs=2, vectorization_mode="sync", fill_cache_dir=None, pool_size=2
    )
    obs, _ = vec.reset(seed=[0, 1])
    assert obs.shape == (2, OBS_SIZE) and not np.array_equal(obs[0], obs[1])
    for _ in range(5):
        obs, reward, *_ = vec.step(vec.action_space.sample())
    assert reward.shape == (2,)


def test_bad_input_is_refused_clearly(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"fill": 3})
    with pytest.raises(ValueError, match="not a part slot"):
        env.reset(options={"target": 99})
    with pytest.raises(twin.EnvConfigError, match="unknown env option"):
        twin.BinPickingEnv(max_stepz=3)
    with pytest.raises(twin.EnvConfigError, match="max_translation"):
        twin.BinPickingEnv(max_translation=2.0)
    with pytest.raises(twin.EnvConfigError, match="action_mode"):
        twin.BinPickingEnv(action_mode="teleport")
    with pytest.raises(ValueError, match="unknown part"):
        twin.BinPickingEnv(parts="gear:3")


def test_observation_hands_over_the_planned_approach():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=4, pose_noise_position=0.0,
                             pose_noise_angle=0.0)  # fmt: skip
    obs, _ = env.reset(seed=3)
    plan = ScriptedDemonstrator(env, seed=0).reset()  # the fill's clear grasp, true pose
    approach = obs[66:69]
    assert np.allclose(approach, plan.rotation[:, 2], atol=1e-5)
    assert approach[2] < 0  # into the bin
    goal = env.tcp_pose()[0] + obs[18:21]
    for back in (0.10, 0.04):  # on the approach line: no offset; pre-grasp vector along it
        obs = env.place_tcp(goal - back * approach, DOWN)
        assert np.allclose(obs[63:66], 0.0, atol=1e-5)
        assert np.allclose(obs[60:63], (back - 0.10) * approach, atol=1e-5)
    obs = env.place_tcp(goal - 0.10 * approach + [0.03, 0.0, 0.0], DOWN)  # 3 cm off to +x
    offset = np.array([-0.03, 0.0, 0.0])
    assert np.allclose(obs[60:63], offset, atol=1e-5)
    assert np.allclose(obs[63:66], offset - (offset @ approach) * approach, atol=1e-5)


def test_docstring_has_the_gymnasium_sections():
    doc = twin.BinPickingEnv.__doc__
    for section in ("## Action space", "## Rewards", "## Starting State", "## Episode End"):
        assert section in doc
    assert "## Arguments" in doc and "## Version history" in doc
    for name in ("max_steps", "success_reward", "dense_angle_weight", "pool_seed"):
        assert f"``{name}``" in doc  # every reward and observation option in the table


def test_reward_terms_are_reported_and_sum_to_the_reward(env):
    _, info = env.reset(seed=4)
    assert info["reward_terms"] == {"success": 0.0, "collision": 0.0, "shaping": 0.0}
    plan = planned_grasp(env)
    env.place_tcp(plan.pregrasp, plan.rotation)
    _, reward, _, _, info = env.step(np.array([0, 0, -0.5, 0, 0, 0], np.float32))
    terms = info["reward_terms"]
    assert terms["shaping"] != 0.0 and terms["success"] == terms["collision"] == 0.0
    assert reward == sum(terms.values())
    env.place_tcp(plan.position, plan.rotation)
    _, reward, terminated, _, info = env.step(ZERO)
    assert terminated and info["reward_terms"]["success"] == env.config.success_reward
    assert reward == pytest.approx(sum(info["reward_terms"].values()))

"""The observation vector is the documented layout, number for number, and the goal guidance
is the composition of the rotation helpers it writes out (the slow reference path)."""

import numpy as np
import pytest

import twin
from twin.grasping import PREGRASP_DISTANCE
from twin.observation import ABSENT, APPROACH_AT, N_NEIGHBOURS, OBS_SIZE
from twin.rotations import quat_axes, quat_conj, quat_mul, quat_to_rotvec3


def _reference(env, goal) -> np.ndarray:
    """The layout of BinPickingEnv's docstring, rebuilt with numpy from the env's state."""
    p, q = np.array(env._p), list(env._q)
    tx, _, tz = (np.array(v) for v in quat_axes(q))
    e = np.array(goal.goal) - p
    rots = [quat_to_rotvec3(quat_mul(pref, quat_conj(q))) for pref in goal.preferred]
    rot, angle = rots[1] if rots[1][1] < rots[0][1] else rots[0]
    hx, hy = env.config.scene.carrier.half_inner
    obs = np.zeros(OBS_SIZE)
    obs[0:3], obs[3:6], obs[6:9] = p, tx, tz
    obs[9:12], obs[12:15], obs[15:18] = env._est_pos, env._est_rot[:, 0], env._est_rot[:, 2]
    obs[18:21], obs[21:24], obs[24], obs[25] = e, rot, np.sqrt(e @ e), angle
    obs[26:31] = [p[0] + hx, hx - p[0], p[1] + hy, hy - p[1], p[2]]
    obs[31] = env._t / env.config.max_steps
    block = np.tile(ABSENT, (N_NEIGHBOURS, 1))
    for k, slot in enumerate(env._neighbours):
        axis = env.fill.qpos[slot, 3:]
        main = np.array(quat_axes(list(axis))).T @ env._axes[slot]
        block[k] = [*(env.fill.qpos[slot, :3] - p), *(main if main[2] >= 0 else -main), 0.0]
        block[k, 6] = env._radii[slot]
    obs[32:APPROACH_AT] = block.ravel()
    a = np.array(goal.approach)
    obs[APPROACH_AT : APPROACH_AT + 3] = e - a * PREGRASP_DISTANCE
    obs[APPROACH_AT + 3 : APPROACH_AT + 6] = e - a * (e @ a)
    obs[APPROACH_AT + 6 :] = a
    return obs.astype(np.float32)


@pytest.mark.parametrize("env_class", [twin.BinPickingEnv, twin.BinPickingEnvV2])
def test_each_step_writes_the_documented_layout(env_class):
    env = env_class(fill_cache_dir=None, pool_size=2, parts="shifting_rod:3")  # 2 absent
    rng = np.random.default_rng(0)
    steps = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        assert len(env._neighbours) == 2
        done = False
        while not done and steps < 150 * (seed + 1):
            ref = _reference(env, env._est_target)
            # the neighbour axes go through quat_axes here and quat_to_mat in the env
            assert np.allclose(obs, ref, rtol=0, atol=1e-6)
            i = np.arange(OBS_SIZE)
            exact = i[(i < 32) | (i >= APPROACH_AT) | ((i - 32) % 7 < 3)]  # all but the axes
            assert np.array_equal(obs[exact], ref[exact])
            obs, _, terminated, truncated, _ = env.step(
                rng.uniform(-0.6, 0.6, 6).astype(np.float32)
            )
            done = terminated or truncated
            steps += 1
    assert steps > 100


def test_guidance_is_the_rotation_helpers_written_out():
    env = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=2)
    env.reset(seed=1)
    goal = env._est_target
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q = (q / np.linalg.norm(q)).tolist()
        p = rng.uniform(-0.1, 0.1, 3).tolist()
        e, _, rot, angle = goal.guidance(p, q)
        inv = quat_conj(q)
        (r0, a0), (r1, a1) = (quat_to_rotvec3(quat_mul(pref, inv)) for pref in goal.preferred)
        assert (rot, angle) == ((r1, a1) if a1 < a0 else (r0, a0))
        assert e == [goal.goal[i] - p[i] for i in range(3)]

"""The lift check's reduced models (free bodies for the moving parts only) give the same
physics as the reference model (a free body for every slot): the verdicts, the rise and the
finger contacts of every grasp, and through the env the same outcomes, observations and rewards.
"""

import mujoco
import numpy as np
import pytest

import twin
from twin.demonstrator import ScriptedDemonstrator
from twin.lift_check import LiftCheck
from twin.rotations import quat_to_mat

SEEDS = range(6)  # demonstrator episodes, pool of 4 fills


def _grasps(env: twin.BinPickingEnvV2) -> list[tuple]:
    """Lift-check inputs: the demonstrator's final poses, and poses around each planned grasp
    (short of the shaft, at the goal depth, deep, off to the side) that hold or drop."""
    out = []
    demo = ScriptedDemonstrator(env, seed=0)
    for seed in SEEDS:
        env.reset(seed=seed)
        demo.reset()
        fill, target = env.fill, env.target
        pos, rot = env.target_pose()
        local = fill.grasp[target]
        g_pos, g_rot = pos + rot @ local[:3], rot @ quat_to_mat(local[3:])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(g_rot).ravel())
        for depth, side in ((-0.006, 0.0), (env.goal_depth, 0.0), (0.011, 0.0), (0.007, 0.006)):
            tcp = g_pos + g_rot[:, 2] * depth + g_rot[:, 0] * side
            out.append((fill.qpos, fill.in_bin, target, tcp, quat))
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(demo.act())
            done = terminated or truncated
        if info["grasp_pose"]:
            out.append((fill.qpos, fill.in_bin, target, np.array(env._p), np.array(env._q)))
    return out


def test_reduced_models_give_the_reference_verdicts():
    env = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=4)
    grasps = _grasps(env)
    reduced, reference = LiftCheck(env.config.scene), LiftCheck(env.config.scene, reduced=False)
    results = [(reduced.check(*g), reference.check(*g)) for g in grasps]
    for new, ref in results:
        assert (new.held, new.finger_contacts) == (ref.held, ref.finger_contacts)
        assert new.rise == pytest.approx(ref.rise, abs=1e-9)
    held = sum(ref.held for _, ref in results)
    assert 0 < held < len(results), "the poses should both hold and drop"
    # one model per kind of moving set, reused; far fewer degrees of freedom than 63
    assert all(p.model.nv < reference.model.nv for p in reduced._reduced.values())


def test_the_env_steps_the_same_with_either_lift_check():
    """Demonstrator and random actions on fixed seeds: observations, rewards and infos equal."""
    fast = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=4)
    slow = twin.BinPickingEnvV2(fill_cache_dir=None, pool_size=4)
    slow.lift_check = LiftCheck(slow.config.scene, reduced=False)
    assert fast.lift_check.reduced and not slow.lift_check.reduced
    rng = np.random.default_rng(0)
    lifts = 0
    for seed in SEEDS:
        demo = ScriptedDemonstrator(fast, seed=seed)
        for kind in ("demonstrator", "random"):
            obs_f, _ = fast.reset(seed=seed)
            obs_s, _ = slow.reset(seed=seed)
            demo.reset()
            assert np.array_equal(obs_f, obs_s)
            done = False
            while not done:
                a = demo.act() if kind == "demonstrator" else rng.uniform(-1, 1, 6)
                a = np.asarray(a, np.float32)
                obs_f, r_f, term_f, trunc_f, info_f = fast.step(a)
                obs_s, r_s, term_s, trunc_s, info_s = slow.step(a)
                assert np.array_equal(obs_f, obs_s)
                assert (r_f, term_f, trunc_f) == (r_s, term_s, trunc_s)
                assert info_f == info_s
                lifts += info_f["lift"] is not None
                done = term_f or trunc_f
    assert lifts >= 4

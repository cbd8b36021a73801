import numpy as np
import pytest

import twin
from twin.demonstrator import DemonstratorConfig, ScriptedDemonstrator
from twin.rollout import record


def run(env, demo, seeds):
    return [record(env, demo.act, seed=s, on_reset=demo.reset) for s in seeds]


@pytest.mark.slow  # seconds of training/allocation: make test, not test-fast
def test_demonstrator_succeeds_on_a_ci_sized_sample():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=64)
    demo = ScriptedDemonstrator(env, seed=0)
    rollouts = run(env, demo, range(1000, 1040))
    success = np.mean([r.success for r in rollouts])
    assert success >= 0.9, f"demonstrator succeeded in only {success:.0%}"
    # human-like: slower than a straight-line policy needs (about 30 steps here)
    assert np.mean([r.length for r in rollouts]) > 45


def test_demonstrator_grasps_every_builtin_part():
    env = twin.BinPickingEnv(
        fill_cache_dir=None, pool_size=16, parts="shifting_rod:4,flange_disc:3,l_bracket:3"
    )
    demo = ScriptedDemonstrator(env, seed=1)
    grasped = set()
    for seed in range(30):
        rollout = record(env, demo.act, seed=seed, on_reset=demo.reset)
        if rollout.success:
            grasped.add(env.scene.specs[env.target].name)
    assert grasped == {"shifting_rod", "flange_disc", "l_bracket"}


def test_rollout_pairs_each_action_with_the_state_it_was_taken_in():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=2)
    demo = ScriptedDemonstrator(env, seed=2)
    r = record(env, demo.act, seed=7, on_reset=demo.reset)
    assert r.observations.shape == (r.length + 1, 69) and r.actions.shape == (r.length, 6)
    assert np.allclose(r.observations[0, :3], r.mj_state[0, :3])  # obs[0] is where a[0] acted
    assert np.allclose(r.observations[1, :3], r.mj_state[1, :3])
    assert r.terminations[-1] or r.truncations[-1]
    assert not (r.terminations[:-1] | r.truncations[:-1]).any()
    assert (np.abs(r.actions) <= 1).all()
    assert r.grasp_duration == pytest.approx(r.length * 0.04)


def test_noise_and_hesitation_are_configurable():
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=4)
    calm = ScriptedDemonstrator(env, DemonstratorConfig(noise=0.0, hesitation=0.0), seed=0)
    hesitant = ScriptedDemonstrator(env, DemonstratorConfig(hesitation=0.2), seed=0)
    calm_len = np.mean([r.length for r in run(env, calm, range(8))])
    hesitant_len = np.mean([r.length for r in run(env, hesitant, range(8))])
    assert hesitant_len > calm_len * 1.2
    with pytest.raises(ValueError, match="hesitation"):
        DemonstratorConfig(hesitation=1.5)


def test_the_correction_alone_grasps_like_the_demonstrator():
    """correction() reads its leg off the pose, so played on its own it still grasps."""
    env = twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=1)
    demo = ScriptedDemonstrator(env, seed=0)
    for seed in (3_000_000, 3_000_041):
        rollout = record(env, lambda _: demo.correction(), seed=seed,
                         options={"fresh_fill": True}, on_reset=demo.reset)  # fmt: skip
        assert rollout.success, f"scene {seed}: the correction policy did not grasp"


def test_a_correction_off_the_route_lifts_out_before_crossing():
    """A learner low in the bin and off the approach line is sent straight up (DAgger labels)."""
    env = twin.BinPickingEnvV3(fill_cache_dir=None, pool_size=1)
    env.reset(seed=3_000_000, options={"fresh_fill": True})
    demo = ScriptedDemonstrator(env, seed=0)
    plan = demo.reset()
    _, rot = env.tcp_pose()
    off = plan.pregrasp + np.array([0.04, 0.0, -0.05])  # beside the approach, below the transit
    env.place_tcp(off, rot)
    action = demo.correction()
    assert action[2] > 0.3 and np.abs(action[:2]).max() < 1e-6
    with pytest.raises(RuntimeError):
        ScriptedDemonstrator(env, seed=0).correction()  # no plan before reset()

"""GAIL: the discriminator separates expert from random steps and pays the expert-like ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from tests.trainer.reach_env import ReachEnv
from trainer.gail import GAIL, GAILSettings


def _random_steps(n: int, seed: int) -> tuple[th.Tensor, th.Tensor]:
    env, rng = ReachEnv(), np.random.default_rng(seed)
    obs_rows, actions = [], []
    obs, _ = env.reset(seed=seed)
    while len(obs_rows) < n:
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        obs_rows.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    return th.as_tensor(np.array(obs_rows)), th.as_tensor(np.array(actions))


def _trained(demos, settings: GAILSettings, steps: int = 800) -> GAIL:
    obs, actions = th.as_tensor(demos.obs), th.as_tensor(demos.actions)
    gail = GAIL(obs, actions, th.ones(len(obs)), settings, seed=0)
    policy_obs, policy_actions = _random_steps(2000, seed=1)
    gail.update(policy_obs, policy_actions, n_steps=steps, batch_size=128)
    return gail


@pytest.mark.parametrize(
    ("use_vail", "min_acc", "min_ratio"), [(False, 0.85, 2.0), (True, 0.75, 1.5)]
)
def test_discriminator_separates_expert_from_random_steps(demos, use_vail, min_acc, min_ratio):
    """With ML-Agents' penalty (‖∇D‖ → 1) D stays smooth, yet tells the two apart."""
    settings = GAILSettings(strength=1.0, use_actions=True, use_vail=use_vail, learning_rate=1e-3)
    gail = _trained(demos, settings)
    held_out_obs, held_out_actions = _random_steps(500, seed=99)
    stats = gail.loss(
        gail._inputs(gail.expert_obs, gail.expert_actions),
        gail.weights,
        gail._inputs(held_out_obs, held_out_actions),
    )[1]
    assert (stats["gail/expert_acc"] + stats["gail/policy_acc"]) / 2 > min_acc
    assert min(stats["gail/expert_acc"], stats["gail/policy_acc"]) > 0.6
    expert_reward = gail.reward(gail.expert_obs, gail.expert_actions).mean()
    random_reward = gail.reward(held_out_obs, held_out_actions).mean()
    assert expert_reward > min_ratio * random_reward
    if use_vail:
        assert "gail/kl" in stats and gail.beta >= 0.0


def test_reward_is_strength_times_minus_log_one_minus_d(demos):
    gail = _trained(demos, GAILSettings(strength=0.1, use_actions=True), steps=20)
    obs, actions = _random_steps(64, seed=3)
    with th.no_grad():
        d = th.sigmoid(gail.discriminator(gail._inputs(obs, actions))[0])
    reward = gail.reward(obs, actions)
    assert th.all(reward >= 0), "−log(1 − D) is never negative"
    assert th.allclose(reward, -0.1 * th.log(1 - d * (1 - 1e-7)), atol=1e-6)


def test_zero_weight_expert_steps_do_not_count_as_expert(demos):
    """Per-sample weights scale the expert term: weight-0 steps are not pushed towards 'expert'."""
    obs, actions = th.as_tensor(demos.obs), th.as_tensor(demos.actions)
    n = len(obs)
    flipped = th.cat([actions, -actions])  # the second half: wrong actions, weight 0
    weights = th.cat([th.full((n,), 2.0), th.zeros(n)])
    settings = GAILSettings(use_actions=True, learning_rate=1e-3)
    gail = GAIL(th.cat([obs, obs]), flipped, weights, settings, seed=0)
    policy_obs, policy_actions = _random_steps(2000, seed=1)
    gail.update(policy_obs, policy_actions, n_steps=500, batch_size=128)
    good = gail.reward(obs, actions).mean()
    wrong = gail.reward(obs, -actions).mean()
    assert good > 1.5 * wrong


def test_state_dict_round_trip(demos):
    gail = _trained(demos, GAILSettings(use_vail=True), steps=5)
    copy = GAIL(gail.expert_obs, gail.expert_actions, gail.weights, gail.settings, seed=123)
    copy.load_state_dict(gail.state_dict())
    obs, actions = _random_steps(32, seed=5)
    assert th.equal(copy.reward(obs, actions), gail.reward(obs, actions))
    assert copy.beta == gail.beta
    assert th.equal(copy.generator.get_state(), gail.generator.get_state())

"""Q-filtered / advantage-weighted BC: a demo step pulls only where it beats V(s)."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import twin  # noqa: F401  # registers the twin's env ids
from tests.trainer.reach_env import ReachEnv
from trainer.bc import BCSettings
from trainer.demos import DemosError
from trainer.ppo import HybridPPO
from trainer.qfilter import (
    SHAPING_POTENTIALS,
    QFilter,
    QFilterSettings,
    demo_returns,
    discounted_returns,
    shaping_offset,
)


def _filter(mode: str, returns, values, **kw) -> QFilter:
    values_t = th.tensor(values, dtype=th.float32)
    return QFilter(
        QFilterSettings(mode=mode, **kw),
        th.tensor(returns, dtype=th.float32),
        value_fn=lambda obs: values_t[obs[:, 0].long()].unsqueeze(1),  # V of row i is values[i]
    )


def test_q_filter_weights_zero_where_the_value_reaches_the_demo_return():
    returns, values = [1.0, 0.5, 0.2, 0.9], [0.5, 0.5, 0.5, 1.0]
    qf = _filter("q", returns, values)
    idx = th.arange(4)
    obs = idx.float().unsqueeze(1)
    assert qf.weights(idx, obs).tolist() == [1.0, 0.0, 0.0, 0.0]  # V >= G: no pull (ties too)
    assert qf.last_kept == 0.25


def test_awac_weights_are_exp_advantage_clipped():
    qf = _filter("awac", [1.0, 0.5, 0.0], [0.5, 0.5, 2.0], beta=0.1, max_weight=20.0)
    w = qf.weights(th.arange(3), th.arange(3).float().unsqueeze(1))
    assert w.tolist() == pytest.approx([20.0, 1.0, float(np.exp(-20.0))], rel=1e-5)


def test_discounted_returns_restart_at_each_episode():
    rewards = np.array([0.0, 0.0, 1.0, 0.0, 1.0])
    episodes = np.array([0, 0, 0, 1, 1])
    assert discounted_returns(rewards, episodes, 0.5).tolist() == [0.25, 0.5, 1.0, 0.5, 1.0]
    demos = SimpleNamespace(rewards=rewards, dones=np.array([0, 0, 1, 0, 1], bool))
    assert demo_returns(demos, 0.5).tolist() == [0.25, 0.5, 1.0, 0.5, 1.0]
    with pytest.raises(DemosError, match="rewards"):
        demo_returns(SimpleNamespace(dones=demos.dones), 0.5)


def test_shaping_offset_puts_the_demo_return_on_the_shaped_basis_only_while_shaping():
    on = [True]
    offset = shaping_offset("avstudio/BinPicking-v2", 5.0, 0.3, lambda: on[0])
    obs = th.zeros(2, 69)
    obs[:, 24], obs[:, 25] = th.tensor([0.1, 0.2]), th.tensor([1.0, 0.0])
    assert offset(obs).tolist() == pytest.approx([5 * (0.1 + 0.3), 5 * 0.2])  # -scale × phi
    on[0] = False
    assert offset(obs) == 0.0
    assert shaping_offset("avstudio-test/Reach-v0", 5.0, 0.3, lambda: True) is None


def _reach_demos(demos) -> SimpleNamespace:
    """The shared reach demos with sparse rewards: +1 on each episode's last step."""
    return SimpleNamespace(**vars(demos), rewards=demos.dones.astype(np.float32))


def _model(demos, mode: str = "q") -> HybridPPO:
    venv = make_vec_env(ReachEnv, n_envs=1, seed=0)
    return HybridPPO(
        "MlpPolicy", venv, seed=0, n_steps=64, batch_size=64,
        policy_kwargs={"net_arch": [32, 32]}, demos=_reach_demos(demos),
        behavioral_cloning=BCSettings(
            strength=1.0, num_epoch=1, batch_size=64, q_filter=QFilterSettings(mode=mode)
        ),
    )  # fmt: skip


def _actor(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.mlp_extractor.policy_net.parameters()]


def test_bc_leaves_the_actor_alone_where_the_critic_already_values_states_above_the_demos(demos):
    model = _model(demos)
    with th.no_grad():
        model.policy.value_net.bias.fill_(100.0)  # V(s) ≈ 100 > any demo return (≤ 1)
    before = _actor(model)
    stats = model.bc.update(num_timesteps=0)
    assert stats["bc/q_kept"] == 0.0
    assert all(th.equal(a, b) for a, b in zip(before, _actor(model), strict=True))
    with th.no_grad():
        model.policy.value_net.bias.fill_(-100.0)  # every demo step beats the policy
    stats = model.bc.update(num_timesteps=0)
    assert stats["bc/q_kept"] == 1.0
    assert not all(th.equal(a, b) for a, b in zip(before, _actor(model), strict=True))


def test_with_gail_the_demo_return_counts_the_discriminator_reward_as_the_critic_does(demos):
    from trainer.gail import GAILSettings

    venv = make_vec_env(ReachEnv, n_envs=1, seed=0)
    model = HybridPPO(
        "MlpPolicy", venv, seed=0, n_steps=64, batch_size=64,
        policy_kwargs={"net_arch": [32, 32]}, demos=_reach_demos(demos),
        behavioral_cloning=BCSettings(num_epoch=1, batch_size=64, q_filter=QFilterSettings()),
        gail=GAILSettings(strength=0.1, hidden_units=16),
    )  # fmt: skip
    plain = model.bc.q_filter.returns.clone()
    with_gail = model._demo_returns_with_gail()
    assert bool((with_gail > plain).all())  # GAIL's reward is positive on every step


@pytest.mark.parametrize("env_id", ["avstudio/BinPicking-v2", "avstudio/BinPicking-v3"])
def test_the_shaping_columns_are_the_envs_potential(env_id):
    """Q-filtering rebuilds phi from these columns: they must be the env's own potential."""
    env = gym.make(env_id, fill_cache_dir=None, pool_size=1).unwrapped
    obs, _ = env.reset(seed=0)
    dist, angle = SHAPING_POTENTIALS[env_id]
    weight = env.config.dense_angle_weight
    assert -(obs[dist] + weight * obs[angle]) == pytest.approx(env._potential(), abs=1e-6)

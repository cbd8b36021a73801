"""Behavioral cloning: the schedule, the action spaces, the weights, and that it imitates."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env

from tests.trainer.reach_env import ReachEnv, success_rate
from trainer.bc import BCSettings, BehavioralCloning, policy_space_actions
from trainer.demos import INTERVENTION, PRE_INTERVENTION, check_demos, sample_weights
from trainer.ppo import HybridPPO
from trainer.sac import HybridSAC


def _bc_only(algo: type, demos, loss: str = "mse", label_weights=None):
    venv = make_vec_env(ReachEnv, n_envs=1, seed=0)
    kwargs = {"learning_starts": 0} if algo is HybridSAC else {"n_steps": 64, "batch_size": 64}
    return algo(
        "MlpPolicy",
        venv,
        seed=0,
        learning_rate=1e-3,
        policy_kwargs={"net_arch": [64, 64]},
        demos=demos,
        behavioral_cloning=BCSettings(strength=1.0, loss=loss, num_epoch=10, batch_size=64),
        label_weights=label_weights,
        **kwargs,
    )


def _clone(model, updates: int = 40) -> float:
    for _ in range(updates):
        model.bc.update(num_timesteps=0)
    return success_rate(lambda obs: model.predict(obs, deterministic=True)[0], n_episodes=40)


def test_learning_rate_is_strength_times_base_and_reaches_zero_at_steps():
    params = [th.nn.Parameter(th.zeros(2))]
    bc = BehavioralCloning(
        params,
        sample_fn=lambda obs: params[0].expand(len(obs), 2),
        log_prob_fn=lambda obs, a: -((a - params[0]) ** 2).sum(1),
        obs=th.zeros(8, 3),
        actions=th.ones(8, 2),
        weights=th.ones(8),
        settings=BCSettings(strength=0.2, steps=1000, batch_size=4),
        base_lr=3e-4,
        seed=0,
    )
    assert bc.learning_rate(0) == pytest.approx(0.2 * 3e-4)
    assert bc.learning_rate(500) == pytest.approx(0.1 * 3e-4)
    assert bc.learning_rate(1000) == 0.0
    assert bc.learning_rate(5000) == 0.0
    assert bc.update(num_timesteps=1000) == {"bc/lr": 0.0}
    assert bc.optimizer.param_groups[0]["lr"] == 0.0
    assert th.equal(params[0], th.zeros(2)), "a zero rate must leave the actor alone"
    constant = BehavioralCloning(
        params,
        bc.sample_fn,
        bc.log_prob_fn,
        bc.obs,
        bc.actions,
        bc.weights,
        BCSettings(steps=0),
        1e-3,
        0,
    )
    assert constant.learning_rate(10**9) == pytest.approx(1e-3)


@pytest.mark.slow  # seconds of training: make test, not test-fast
@pytest.mark.parametrize(
    ("algo", "loss"),
    [(HybridPPO, "mse"), (HybridPPO, "nll"), (HybridSAC, "mse"), (HybridSAC, "nll")],
)
def test_bc_alone_succeeds_far_more_often_than_random(demos, algo, loss):
    random = success_rate("random", n_episodes=40)
    cloned = _clone(_bc_only(algo, demos, loss))
    assert random <= 0.15
    assert cloned >= 0.8, f"{algo.__name__}/{loss}: BC policy succeeded {cloned:.0%}"


def test_demo_actions_are_mapped_into_the_policy_space():
    """PPO's Gaussian lives in env units; SAC's squashed actor in [-1, 1] (Pendulum acts in ±2)."""
    venv = make_vec_env(lambda: gym.make("Pendulum-v1"), n_envs=1, seed=0)
    env_actions = np.array([[2.0], [-1.0], [0.5]], np.float32)
    ppo = HybridPPO("MlpPolicy", venv, n_steps=64, batch_size=64)
    sac = HybridSAC("MlpPolicy", venv)
    assert np.array_equal(policy_space_actions(ppo.policy, env_actions, "mse"), env_actions)
    assert np.allclose(
        policy_space_actions(sac.policy, env_actions, "mse"), [[1.0], [-0.5], [0.25]]
    )
    assert policy_space_actions(sac.policy, env_actions, "nll").max() < 1.0  # atanh stays finite


@pytest.mark.slow  # seconds of training/allocation: make test, not test-fast
def test_label_weights_decide_which_steps_are_cloned(demos):
    """Pre-intervention steps carry wrong actions; weighting them 0 clones only the corrections."""
    n = len(demos.obs)
    mixed = SimpleNamespace(
        obs=np.concatenate([demos.obs, demos.obs]),
        actions=np.concatenate([demos.actions, -demos.actions]),
        next_obs=np.concatenate([demos.next_obs, demos.next_obs]),
        dones=np.concatenate([demos.dones, demos.dones]),
        labels=np.array([INTERVENTION] * n + [PRE_INTERVENTION] * n, np.int8),
        weights=np.ones(2 * n, np.float32),
    )
    weights = sample_weights(mixed, {INTERVENTION: 1.0, PRE_INTERVENTION: 0.0})
    assert weights.mean() == pytest.approx(1.0)
    assert np.all(weights[n:] == 0)
    assert np.all(sample_weights(mixed, None) == 1.0), "off by default: uniform weights"
    weighted = _clone(
        _bc_only(HybridPPO, mixed, label_weights={INTERVENTION: 1.0, PRE_INTERVENTION: 0.0})
    )
    unweighted = _clone(_bc_only(HybridPPO, mixed))
    assert weighted >= 0.8 > unweighted + 0.3


def test_demos_in_another_action_scale_are_refused(demos):
    env = ReachEnv()
    scaled = SimpleNamespace(**{**vars(demos), "actions": demos.actions * 3.0})
    with pytest.raises(ValueError, match="outside the env action space"):
        check_demos(scaled, env.observation_space, env.action_space)
    short = SimpleNamespace(**{**vars(demos), "obs": demos.obs[:, :5]})
    with pytest.raises(ValueError, match=r"demos\.obs rows have shape"):
        check_demos(short, env.observation_space, env.action_space)
    with pytest.raises(ValueError, match="lack field"):
        check_demos(SimpleNamespace(obs=demos.obs), env.observation_space, env.action_space)


def _mean_action_mse(model, demos) -> float:
    obs = th.as_tensor(np.asarray(demos.obs, np.float32))
    with th.no_grad():
        mean = model.policy.get_distribution(obs).get_actions(deterministic=True)
    return float(((mean - th.as_tensor(np.asarray(demos.actions, np.float32))) ** 2).mean())


def test_bc_moves_the_mean_towards_the_demos_and_leaves_log_std_alone(demos):
    """BC fits the mean action; PPO's exploration noise log σ is not in BC's optimizer."""
    model = _bc_only(HybridPPO, demos)
    log_std = model.policy.log_std.detach().clone()
    assert all(p is not model.policy.log_std for p in model.bc.parameters)
    before = _mean_action_mse(model, demos)
    for _ in range(10):
        model.bc.update(num_timesteps=0)
    assert th.equal(model.policy.log_std.detach(), log_std)
    assert _mean_action_mse(model, demos) < 0.5 * before


def test_sac_bc_takes_one_minibatch_per_gradient_step(demos):
    """Not whole epochs at every `train` call (one call per env step with train_freq=1)."""
    model = _bc_only(HybridSAC, demos)
    in_bc = {id(p) for p in model.bc.parameters}
    names = [n for n, p in model.actor.named_parameters() if id(p) in in_bc]
    assert names and not any(n.startswith("log_std") for n in names)
    model.learn(total_timesteps=30)
    first = model.bc.parameters[0]
    assert model._n_updates > 10
    assert int(model.bc.optimizer.state[first]["step"]) == model._n_updates
    assert model.bc.n_updates == model._n_updates  # one update call per train call (1 step)


def _ppo(demos, pretrain_steps: int) -> HybridPPO:
    venv = make_vec_env(ReachEnv, n_envs=1, seed=0)
    return HybridPPO(
        "MlpPolicy", venv, seed=0, n_steps=64, batch_size=64,
        policy_kwargs={"net_arch": [64, 64]}, demos=demos,
        behavioral_cloning=BCSettings(batch_size=64, pretrain_steps=pretrain_steps),
    )  # fmt: skip


def test_pretrain_starts_ppo_at_the_clone_and_leaves_log_std_and_the_critic(demos):
    """behavioral_cloning.pretrain_steps: the learner's first rollout is the clone's."""
    cold, warm = _ppo(demos, 0), _ppo(demos, 400)
    assert _mean_action_mse(warm, demos) < 0.3 * _mean_action_mse(cold, demos)
    assert th.equal(warm.policy.log_std, cold.policy.log_std)
    values = warm.policy.value_net.parameters(), cold.policy.value_net.parameters()
    assert all(th.equal(a, b) for a, b in zip(*values, strict=True))
    assert all(p.requires_grad for p in warm.policy.parameters())  # PPO still trains it all
    assert _clone(warm, updates=0) > _clone(cold, updates=0) + 0.3


def test_pretrain_is_refused_for_sac():
    from trainer.config import ConfigError, validate_config

    data = {
        "method": "x",
        "trainer_type": "sac",
        "env": {"id": "avstudio/BinPicking-v3"},
        "behavioral_cloning": {"pretrain_steps": 10},
        "demos": [{"mode": "vr", "status": "accepted", "fault": False, "limit": 5}],
    }
    with pytest.raises(ConfigError, match="pretrain_steps"):
        validate_config(data, source="test")

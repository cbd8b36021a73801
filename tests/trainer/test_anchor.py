"""The demo anchor (DAPG / Kickstarting) inside PPO's step, and the floor under log σ."""

from __future__ import annotations

import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from tests.trainer.reach_env import ReachEnv
from trainer.anchor import AnchorSettings
from trainer.ppo import HybridPPO

KW = {"n_steps": 128, "batch_size": 64, "n_epochs": 2, "policy_kwargs": {"net_arch": [32, 32]}}


def _venv():
    return make_vec_env(lambda: ReachEnv(max_steps=40), n_envs=2, seed=0)


def _params(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


def test_weight_decays_as_configured():
    linear = AnchorSettings(weight=0.2, decay="linear", steps=1000)
    assert [linear.weight_at(t) for t in (0, 500, 1000, 5000)] == pytest.approx([0.2, 0.1, 0, 0])
    half = AnchorSettings(weight=0.2, decay="exponential", steps=1000)
    assert [half.weight_at(t) for t in (0, 1000, 2000)] == pytest.approx([0.2, 0.1, 0.05])
    assert AnchorSettings(weight=0.2, steps=0).weight_at(10**9) == 0.2


@pytest.mark.parametrize("kind", ["dapg", "kl"])
def test_weight_zero_is_plain_ppo(kind, demos):
    """At weight 0 (from the start, or once decayed) the anchor does nothing: SB3's PPO."""
    zero = AnchorSettings(kind=kind, weight=0.0, pretrain_steps=10)
    a = HybridPPO("MlpPolicy", _venv(), seed=3, demos=demos, demo_anchor=zero, **KW).learn(512)
    b = PPO("MlpPolicy", _venv(), seed=3, **KW).learn(512)
    assert all(th.equal(x, y) for x, y in zip(_params(a), _params(b), strict=True))
    ended = AnchorSettings(kind=kind, weight=0.5, steps=1, pretrain_steps=10)  # 0 from step 1
    c = HybridPPO("MlpPolicy", _venv(), seed=3, demos=demos, demo_anchor=ended, **KW).learn(512)
    assert all(th.equal(x, y) for x, y in zip(_params(c), _params(b), strict=True))
    assert c.anchor.n_steps == 0


@pytest.mark.parametrize("kind", ["dapg", "kl"])
def test_the_anchor_enters_ppo_steps_and_leaves_log_std_alone(kind, demos):
    on = AnchorSettings(kind=kind, weight=1.0, pretrain_steps=50)
    model = HybridPPO("MlpPolicy", _venv(), seed=3, demos=demos, demo_anchor=on, **KW)
    obs, target, weights = model._anchor_batch(*model._demo_tensors(), th.Generator())  \
        if kind == "dapg" else (None, None, None)  # fmt: skip
    if kind == "dapg":
        loss = model.anchor.loss(obs, target, weights)
        loss.backward()
        assert model.policy.log_std.grad is None or not model.policy.log_std.grad.any()
        model.policy.zero_grad()
    model.learn(512)
    plain = PPO("MlpPolicy", _venv(), seed=3, **KW).learn(512)
    assert model.anchor.n_steps > 0 and model.anchor.last_loss > 0
    assert not all(th.equal(x, y) for x, y in zip(_params(model), _params(plain), strict=True))


def test_log_std_floor_holds(demos):
    model = HybridPPO("MlpPolicy", _venv(), seed=3, log_std_min=-0.5, **KW)
    with th.no_grad():
        model.policy.log_std.fill_(-3.0)
    model.learn(512)
    assert float(model.policy.log_std.detach().min()) >= -0.5
    floored = HybridPPO(
        "MlpPolicy", _venv(), seed=3, log_std_min=-0.2,
        policy_kwargs={"net_arch": [32, 32], "log_std_init": -2.0}, n_steps=128, batch_size=64,
    )  # fmt: skip
    assert float(floored.policy.log_std.detach().min()) == pytest.approx(-0.2)  # held from setup on

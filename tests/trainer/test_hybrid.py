"""HybridPPO / HybridSAC: plain SB3 without IL terms, where the terms enter, logs, checkpoints."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from tests.trainer.reach_env import ReachEnv
from trainer.bc import BCSettings
from trainer.gail import GAILSettings
from trainer.ppo import HybridPPO
from trainer.sac import HybridSAC

PPO_KW = {"n_steps": 128, "batch_size": 64, "n_epochs": 2, "policy_kwargs": {"net_arch": [32, 32]}}
SAC_KW = {"learning_starts": 64, "batch_size": 64, "policy_kwargs": {"net_arch": [32, 32]}}
BC = BCSettings(strength=0.5, steps=1024, num_epoch=1, batch_size=64, samples_per_update=128)
GAIL_ON = GAILSettings(strength=0.1, use_actions=True, hidden_units=32)


def _venv(max_steps: int = 40):
    return make_vec_env(lambda: ReachEnv(max_steps=max_steps), n_envs=2, seed=0)


def _params(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


def _same(a: list[th.Tensor], b: list[th.Tensor]) -> bool:
    return all(th.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize(
    ("hybrid", "plain", "kwargs", "steps"),
    [(HybridPPO, PPO, PPO_KW, 512), (HybridSAC, SAC, SAC_KW, 200)],
)
def test_without_il_terms_it_is_exactly_sb3(hybrid, plain, kwargs, steps):
    a = hybrid("MlpPolicy", _venv(), seed=3, **kwargs).learn(steps)
    b = plain("MlpPolicy", _venv(), seed=3, **kwargs).learn(steps)
    assert _same(_params(a), _params(b))


def test_gail_reward_is_in_the_buffer_before_advantages_are_computed(demos, monkeypatch):
    """Each step gets D's reward; a step that terminated its episode also the absorbing
    state's tail (DAC), a time-out does not."""
    model = HybridPPO("MlpPolicy", _venv(max_steps=30), seed=0, demos=demos, gail=GAIL_ON, **PPO_KW)
    monkeypatch.setattr(model.gail, "reward", lambda obs, actions: th.full((len(obs),), 0.25))
    monkeypatch.setattr(model.gail, "terminal_bonus", lambda: 2.0)
    extrinsic, terminal, truncated, seen = [], [], [], {}
    compute = RolloutBuffer.compute_returns_and_advantage

    def spy(buffer, last_values, dones):
        seen["rewards"] = buffer.rewards.copy()
        compute(buffer, last_values, dones)

    monkeypatch.setattr(RolloutBuffer, "compute_returns_and_advantage", spy)

    class RecordEnvRewards(BaseCallback):
        def _on_step(self) -> bool:
            extrinsic.append(self.locals["rewards"].copy())
            cut = [i.get("TimeLimit.truncated", False) for i in self.locals["infos"]]
            terminal.append(self.locals["dones"] & ~np.array(cut))
            truncated.append(np.array(cut))
            return True

    model.learn(PPO_KW["n_steps"] * 2, callback=RecordEnvRewards())  # one rollout
    terminal, truncated = np.array(terminal), np.array(truncated)
    assert truncated.any() and terminal.any(), "the test needs both endings in the rollout"
    rewards = np.array(extrinsic)  # SB3 adds γ V(s_T) to a time-out's reward after the callback
    rewards[truncated] = seen["rewards"][truncated] - 0.25
    assert np.allclose(seen["rewards"], rewards + 0.25 + 2.0 * terminal)
    assert np.array_equal(model.rollout_buffer.terminals, terminal)


@pytest.mark.parametrize(("num_epoch", "expected"), [(None, 2 * 4), (1, 4)])
def test_one_discriminator_step_per_minibatch_of_num_epoch_passes(
    demos, monkeypatch, num_epoch, expected
):
    gail = GAILSettings(strength=0.1, use_actions=True, hidden_units=32, num_epoch=num_epoch)
    model = HybridPPO("MlpPolicy", _venv(), seed=0, demos=demos, gail=gail, **PPO_KW)
    steps = []
    step = model.gail.optimizer.step
    monkeypatch.setattr(model.gail.optimizer, "step", lambda: steps.append(1) or step())
    model.learn(PPO_KW["n_steps"] * 2)  # one rollout of 2 envs × 128 = 4 minibatches of 64
    assert len(steps) == expected


def test_logs_every_il_loss_and_reward_signal(demos, tmp_path):
    model = HybridPPO(
        "MlpPolicy", _venv(), seed=0, demos=demos, behavioral_cloning=BC, gail=GAIL_ON, **PPO_KW
    )
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(2048)
    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    keys = set(rows[0])
    for key in (
        "bc/loss",
        "bc/lr",
        "gail/loss",
        "gail/expert_acc",
        "gail/policy_acc",
        "gail/reward",
        "reward/extrinsic",
    ):
        assert key in keys, key
    lrs = [float(r["bc/lr"]) for r in rows if r["bc/lr"]]
    assert lrs[0] > 0 and lrs[-1] == 0.0 and lrs == sorted(lrs, reverse=True)
    assert model.bc.optimizer.param_groups[0]["lr"] == 0.0  # past BC's 1024 steps


def test_same_seed_same_run(demos):
    def run(seed: int) -> HybridPPO:
        return HybridPPO(
            "MlpPolicy",
            _venv(),
            seed=seed,
            demos=demos,
            behavioral_cloning=BC,
            gail=GAIL_ON,
            **PPO_KW,
        ).learn(512)

    a, b, c = run(1), run(1), run(2)
    assert _same(_params(a), _params(b))
    assert _same(list(a.gail.discriminator.parameters()), list(b.gail.discriminator.parameters()))
    assert not _same(_params(a), _params(c))


@pytest.mark.parametrize(
    ("algo", "kwargs", "steps"), [(HybridPPO, PPO_KW, 512), (HybridSAC, SAC_KW, 200)]
)
def test_checkpoint_keeps_bc_and_gail_state(demos, tmp_path, algo, kwargs, steps):
    venv = _venv()
    model = algo(
        "MlpPolicy", venv, seed=0, demos=demos, behavioral_cloning=BC, gail=GAIL_ON, **kwargs
    ).learn(steps)
    model.save(tmp_path / "model.zip")
    loaded = algo.load(tmp_path / "model.zip", env=venv, demos=demos)
    assert loaded.num_timesteps == model.num_timesteps
    assert loaded.bc.n_updates == model.bc.n_updates > 0
    assert th.equal(loaded.bc.generator.get_state(), model.bc.generator.get_state())
    moments = [s["exp_avg"] for s in loaded.bc.optimizer.state_dict()["state"].values()]
    original = [s["exp_avg"] for s in model.bc.optimizer.state_dict()["state"].values()]
    assert _same(moments, original)
    assert _same(
        list(loaded.gail.discriminator.parameters()), list(model.gail.discriminator.parameters())
    )
    loaded.learn(steps, reset_num_timesteps=False)  # and it trains on
    assert loaded.num_timesteps >= 2 * steps

    inference = algo.load(tmp_path / "model.zip")  # no demos: policy only
    obs = demos.obs[:4]
    assert np.array_equal(
        inference.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )
    inference.set_env(venv)
    with pytest.raises(RuntimeError, match="loaded without demos"):
        inference.learn(steps)


def test_sac_adds_the_gail_reward_when_sampling(demos):
    model = HybridSAC("MlpPolicy", _venv(), seed=0, demos=demos, gail=GAIL_ON, **SAC_KW).learn(200)
    np.random.seed(5)
    shaped = model.replay_buffer.sample(32)
    np.random.seed(5)
    plain = model.replay_buffer.sample_unshaped(32)
    expected = model.gail.reward(plain.observations, plain.actions)  # [-1,1] Box: same space
    expected = expected + plain.dones.reshape(-1) * model.gail.terminal_bonus()  # DAC tail
    assert plain.dones.any(), "the test needs terminal transitions in the batch"
    assert th.allclose(shaped.rewards, plain.rewards + expected.reshape(-1, 1))

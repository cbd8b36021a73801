"""RLPD: the symmetric sampler and its label weights, the batched ensemble, SB3 SAC without
the options, the config section."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import FlattenExtractor

from tests.trainer.reach_env import ReachEnv
from tests.trainer.support import CONFIGS
from trainer.config import ConfigError, load_config
from trainer.demos import INTERVENTION, PRE_INTERVENTION, SIRIUS_LABEL_WEIGHTS
from trainer.ensemble_critic import EnsembleCritic
from trainer.rlpd import RLPDSAC, RLPDSettings
from trainer.rlpd_buffer import RLPDReplayBuffer

KW = {"learning_starts": 64, "batch_size": 64, "policy_kwargs": {"net_arch": [32, 32]}}
OBS = spaces.Box(-1.0, 1.0, (9,), np.float32)
ACT = spaces.Box(-1.0, 1.0, (3,), np.float32)


def _venv():
    return make_vec_env(lambda: ReachEnv(max_steps=40), n_envs=2, seed=0)


def _with_rewards(demos: SimpleNamespace, labels: np.ndarray | None = None) -> SimpleNamespace:
    """The reach demos with a `rewards` column (1 on the terminal step) and other labels."""
    fields = vars(demos) | ({"labels": labels} if labels is not None else {})
    return SimpleNamespace(**fields, rewards=np.asarray(demos.dones, np.float32))


def _buffer(n_online: int = 500) -> RLPDReplayBuffer:
    buffer = RLPDReplayBuffer(1000, OBS, ACT, device="cpu", n_envs=1)
    rng = np.random.default_rng(0)
    for _ in range(n_online):
        obs = rng.uniform(-1, 1, (1, 9)).astype(np.float32)
        buffer.add(obs, obs, rng.uniform(-1, 1, (1, 3)), np.zeros(1), np.zeros(1), [{}])
    return buffer


def _attach(buffer: RLPDReplayBuffer, n: int, weights: np.ndarray, fraction: float = 0.5):
    """Demo row i carries the marker 10 + i in its reward, online rows reward 0."""
    obs = np.zeros((n, 9), np.float32)
    buffer.set_demos(
        obs, np.zeros((n, 3)), obs, 10.0 + np.arange(n), np.zeros(n), weights, fraction, seed=7
    )


def test_every_batch_is_half_demos_and_demo_rows_come_first():
    buffer = _buffer()
    _attach(buffer, 50, np.ones(50))
    for batch in (256, 64, 7):
        data = buffer.sample(batch)
        is_demo = (data.rewards >= 10).reshape(-1).numpy()
        assert is_demo.sum() == round(0.5 * batch) and is_demo[: round(0.5 * batch)].all()
        assert data.observations.shape == (batch, 9) and data.dones.shape == (batch, 1)


def test_without_demos_or_fraction_zero_it_samples_as_sb3():
    for attach in (False, True):
        buffer = _buffer()
        if attach:
            _attach(buffer, 50, np.ones(50), fraction=0.0)
        np.random.seed(3)
        ours = buffer.sample(32)
        np.random.seed(3)
        theirs = super(RLPDReplayBuffer, buffer).sample(32)
        assert all(th.equal(a, b) for a, b in zip(ours, theirs, strict=False) if a is not None)


def test_label_weights_are_sampling_probabilities():
    """Three labels weighted by Sirius' table: the demo half's label counts fit the weights
    (Pearson chi-square, 2 dof, below its 0.1 % quantile 13.8; fixed seed: deterministic)."""
    labels = np.repeat(np.array([-1, INTERVENTION, PRE_INTERVENTION]), 100)
    weights = np.array([SIRIUS_LABEL_WEIGHTS[int(label)] for label in labels])
    buffer = _buffer()
    _attach(buffer, len(labels), weights)
    counts = np.zeros(3)
    for _ in range(200):
        rows = buffer.sample(256).rewards.reshape(-1).numpy()
        rows = rows[rows >= 10].astype(int) - 10
        counts += np.bincount(rows // 100, minlength=3)
    expected = counts.sum() * np.array([1.0, 2.0, 0.1]) / 3.1
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 13.8, (counts, expected)
    assert counts[1] / counts[0] == pytest.approx(2.0, rel=0.05)


def test_the_algorithm_samples_demos_by_their_sirius_weights(demos):
    labels = np.where(np.arange(len(demos.obs)) % 2 == 0, INTERVENTION, PRE_INTERVENTION)
    model = RLPDSAC(
        "MlpPolicy",
        _venv(),
        seed=0,
        demos=_with_rewards(demos, labels),
        label_weights=SIRIUS_LABEL_WEIGHTS,
        **KW,
    )
    p = model.replay_buffer._demo_p
    assert p[0] / p[1] == pytest.approx(2.0 / 0.1)
    assert model.replay_buffer.demo_batch_size(64) == 32


@pytest.mark.parametrize("layer_norm", [True, False])
def test_the_ensemble_equals_n_separate_mlps(layer_norm):
    th.manual_seed(0)
    critic = EnsembleCritic(
        OBS,
        ACT,
        [32, 16],
        FlattenExtractor(OBS),
        9,
        activation_fn=th.nn.ReLU,
        n_critics=5,
        layer_norm=layer_norm,
    )
    with th.no_grad():  # LayerNorm's affine terms off their identity start
        for p in [*critic.ln_weights, *critic.ln_biases]:
            p.add_(th.randn_like(p) * 0.3)
    obs, act = th.randn(64, 9), th.randn(64, 3)
    q = critic.q_all(obs, act)
    assert q.shape == (5, 64, 1)
    for i in range(5):
        member = critic.member(i)
        assert any(isinstance(m, th.nn.LayerNorm) for m in member) == layer_norm
        assert th.allclose(q[i], member(th.cat([obs, act], 1)), atol=1e-5)
    assert len(critic(obs, act)) == 5


def test_with_the_options_off_it_is_sb3_sac():
    """Same seed → same final weights as stock SB3 SAC (equal up to the batched matmul's
    float rounding; any difference in the random stream or the update would be O(1))."""
    for gradient_steps in (1, 2):
        ours = RLPDSAC(
            "MlpPolicy",
            _venv(),
            seed=3,
            rlpd=RLPDSettings.sb3(),
            gradient_steps=gradient_steps,
            **KW,
        ).learn(300)
        sb3 = SAC("MlpPolicy", _venv(), seed=3, gradient_steps=gradient_steps, **KW).learn(300)
        actor, stock = ours.actor.state_dict(), sb3.actor.state_dict()
        assert actor.keys() == stock.keys()
        for key in stock:
            assert th.allclose(actor[key], stock[key], rtol=0, atol=1e-6), key
        for name in ("critic", "critic_target"):
            ensemble, pair = getattr(ours, name), getattr(sb3, name)
            for i in range(2):
                for layer, index in enumerate((0, 2, 4)):
                    linear = getattr(pair, f"qf{i}")[index]
                    assert th.allclose(ensemble.weights[layer][i].T, linear.weight, atol=1e-6)
                    assert th.allclose(ensemble.biases[layer][i, 0], linear.bias, atol=1e-6)
        assert ours.log_ent_coef.item() == pytest.approx(sb3.log_ent_coef.item(), abs=1e-6)
        assert ours.replay_buffer.pos == sb3.replay_buffer.pos


def test_rlpd_trains_with_demos_and_checks_them(demos):
    model = RLPDSAC(
        "MlpPolicy",
        _venv(),
        seed=0,
        demos=_with_rewards(demos),
        rlpd=RLPDSettings(n_critics=4, target_subset=2),
        gradient_steps=2,
        **KW,
    )
    model.learn(200)
    assert model._n_updates > 0 and model.critic.n_critics == 4
    with pytest.raises(ValueError, match="rewards"):
        RLPDSAC("MlpPolicy", _venv(), seed=0, demos=demos, **KW)
    loaded = RLPDSAC("MlpPolicy", _venv(), seed=0, demos=None, **KW)  # inference only
    with pytest.raises(RuntimeError, match="without demos"):
        loaded.learn(100)


def test_the_config_section_is_checked(tmp_path):
    config = load_config(CONFIGS / "rlpd.yaml")
    assert config.rlpd is not None and config.uses_demos and config.trainer_type == "sac"
    text = (CONFIGS / "rlpd.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("target_subset: 2 ", "target_subset: 12 "))
    with pytest.raises(ConfigError, match=r"rlpd\.target_subset"):
        load_config(bad)
    head = text.replace("trainer_type: sac", "trainer_type: ppo").split("hyperparameters:")[0]
    bad.write_text(head + "rlpd: {}\n")
    with pytest.raises(ConfigError, match="trainer_type: sac"):
        load_config(bad)

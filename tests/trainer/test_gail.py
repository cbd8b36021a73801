"""GAIL: the discriminator separates expert from random steps and pays the expert-like ones."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import twin
from tests.trainer.reach_env import ReachEnv
from trainer.gail import GAIL, TIME_FEATURES, GAILSettings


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


@pytest.mark.slow  # seconds of training/allocation: make test, not test-fast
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


def test_absorbing_samples_come_from_terminations_only(demos):
    """DAC: one absorbing sample (zeros, indicator 1) per terminal demo step; a demo cut by a
    time-out (dones False) adds none; a real step's indicator is 0."""
    obs, actions = th.as_tensor(demos.obs), th.as_tensor(demos.actions)
    dones = th.as_tensor(demos.dones)
    cut = dones.clone()
    cut[th.nonzero(dones).flatten()[:5]] = False  # five episodes ended by a time-out instead
    gail = GAIL(obs, actions, th.ones(len(obs)), GAILSettings(), seed=0, expert_dones=cut)
    n, n_terminal = len(obs), int(cut.sum())
    assert 0 < n_terminal == int(dones.sum()) - 5
    assert gail.expert_x.shape == (n + n_terminal, obs.shape[1] + 1)
    assert th.all(gail.expert_x[:n, -1] == 0) and th.all(gail.expert_x[n:, -1] == 1)
    assert th.all(gail.expert_x[n:, :-1] == 0)
    off = GAIL(obs, actions, th.ones(len(obs)), GAILSettings(absorbing=False), seed=0,
               expert_dones=cut)  # fmt: skip
    assert off.expert_x.shape == (n, obs.shape[1]) and off.terminal_bonus() == 0.0


def test_terminal_bonus_is_the_absorbing_states_discounted_tail(demos):
    gail = _trained(demos, GAILSettings(strength=0.1), steps=20)
    with th.no_grad():
        d = th.sigmoid(gail.discriminator(gail.absorbing_inputs(1))[0])[0]
    r_abs = -0.1 * th.log(1 - d * (1 - 1e-7))
    assert gail.terminal_bonus() == pytest.approx(0.99 / 0.01 * float(r_abs), rel=1e-5)


def test_policy_terminals_add_absorbing_samples_to_the_update(demos, monkeypatch):
    gail = GAIL(th.as_tensor(demos.obs), th.as_tensor(demos.actions), th.ones(len(demos.obs)),
                GAILSettings(batch_size=10_000), seed=0)  # fmt: skip
    seen, loss = [], gail.loss
    monkeypatch.setattr(gail, "loss", lambda e, w, p: seen.append(p) or loss(e, w, p))
    policy_obs, policy_actions = _random_steps(100, seed=1)
    terminals = th.zeros(100, dtype=th.bool)
    terminals[[3, 50, 99]] = True
    gail.update(policy_obs, policy_actions, n_steps=1, batch_size=128, terminals=terminals)
    assert seen[0].shape[0] == 103 and int(seen[0][:, -1].sum()) == 3


def test_time_feature_is_dropped_from_the_discriminator_input(demos):
    obs, actions = th.as_tensor(demos.obs), th.as_tensor(demos.actions)
    gail = GAIL(obs, actions, th.ones(len(obs)), GAILSettings(), seed=0, drop_obs=(2,))
    assert gail.expert_x.shape[1] == obs.shape[1] - 1 + 1  # one column less, the indicator
    moved = obs.clone()
    moved[:, 2] += 0.5
    assert th.equal(gail.reward(obs, actions), gail.reward(moved, actions))
    moved[:, 1] += 0.5
    assert not th.equal(gail.reward(obs, actions), gail.reward(moved, actions))


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_the_twins_time_feature_never_reaches_the_discriminator(version):
    """obs[31] = t / max_steps in both twins: HybridPPO finds it from the env's id."""
    import twin
    from trainer.ppo import HybridPPO
    from trainer.train import build_vec_env

    env_id = {"v1": twin.ENV_ID, "v2": twin.ENV_ID_V2}[version]
    venv = build_vec_env(env_id, 1, 0, env_kwargs={"pool_size": 1, "fill_cache_dir": None})
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (64, 69)).astype(np.float32)
    demos = SimpleNamespace(
        obs=obs, next_obs=obs, actions=rng.uniform(-1, 1, (64, 6)).astype(np.float32),
        dones=np.arange(64) % 16 == 15, labels=np.full(64, -1, np.int8),
        weights=np.ones(64, np.float32),
    )  # fmt: skip
    kw = {"n_steps": 64, "batch_size": 64, "demos": demos}
    model = HybridPPO("MlpPolicy", venv, gail=GAILSettings(), **kw)
    assert model.gail.dropped == (TIME_FEATURES[env_id][0],) == (31,)
    assert model.gail.discriminator.encoder[0].in_features == 69 - 1 + 1  # + absorbing flag
    late = obs.copy()
    late[:, 31] = 0.9
    assert th.equal(model.gail.reward(th.as_tensor(obs), th.zeros(64, 6)),
                    model.gail.reward(th.as_tensor(late), th.zeros(64, 6)))  # fmt: skip
    paper = HybridPPO("MlpPolicy", venv, gail=GAILSettings(time_feature=True, absorbing=False),
                      **kw)  # fmt: skip
    assert paper.gail.dropped == () and paper.gail.discriminator.encoder[0].in_features == 69
    venv.close()


@pytest.mark.parametrize("env_id", sorted(twin.ENV_FINGERPRINTS))
def test_every_twin_version_names_its_time_feature(env_id):
    """A twin version missing from TIME_FEATURES would hand the discriminator the pace."""
    env = gym.make(env_id, fill_cache_dir=None, pool_size=1).unwrapped
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(6, np.float32))
    (column,) = TIME_FEATURES[env_id]
    assert obs[column] == pytest.approx(1 / env.config.max_steps)

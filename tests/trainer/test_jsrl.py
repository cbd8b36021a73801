"""JSRL roll-ins: the guide plays the first h steps, h shrinks on the curriculum."""

from __future__ import annotations

import numpy as np
import pytest

from tests.trainer.reach_env import ENV_ID, ReachEnv, ReachExpert
from tests.trainer.support import small_config
from trainer.jsrl import JSRLCurriculum, JSRLRollIn, JSRLSettings
from trainer.ppo import HybridPPO
from trainer.train import build_vec_env, train


def test_horizon_steps_down_to_zero():
    s = JSRLSettings(horizon=40, stages=4)
    assert [s.horizon_at(k) for k in range(6)] == [40, 30, 20, 10, 0, 0]


def test_rollin_plays_the_guide_first_and_episodes_record_who_acted():
    env = JSRLRollIn(ReachEnv(max_steps=40))
    env.set_guide(ReachExpert(noise=0.0).act, 1)
    _, info = env.reset(seed=0)
    assert info["jsrl_guide_steps"] == 1 and env.unwrapped._t == 1
    done, steps = False, 0
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(3, np.float32))
        done, steps = terminated or truncated, steps + 1
        assert info["actor"] == "policy" and info["jsrl_guide_steps"] == 1
    assert list(env.episodes) == [{"guide_steps": 1, "learner_steps": steps}]


def test_the_curriculum_shrinks_the_guide_horizon_as_the_learner_succeeds():
    settings = JSRLSettings(horizon=2, stages=2, success_threshold=0.0, window=2)
    venv = build_vec_env(lambda: ReachEnv(max_steps=40), 2, 0, inner_wrapper=JSRLRollIn)
    venv.env_method("set_guide", ReachExpert(noise=0.0).act, settings.horizon)
    curriculum = JSRLCurriculum(settings)
    model = HybridPPO("MlpPolicy", venv, seed=0, n_steps=64, batch_size=64, n_epochs=1)
    model.learn(64 * 2 * 4, callback=curriculum)
    horizons = [h["horizon"] for h in curriculum.history]
    assert horizons == [2, 1, 0]
    assert venv.get_attr("guide_steps") == [0, 0]


@pytest.mark.slow  # seconds of training: make test, not test-fast
def test_a_jsrl_config_trains_with_a_bc_guide(demos, tmp_path):
    jsrl = {"horizon": 2, "stages": 2, "success_threshold": 0.0, "window": 2, "pretrain_steps": 20}
    config = small_config("rl", steps=2048, jsrl=jsrl, demos=[{"mode": "vr"}])
    result = train(config, env=ENV_ID, out_dir=tmp_path, demos=demos, progress_bar=False)
    assert result.metrics["jsrl"][0]["horizon"] == 2
    assert result.model.guide is not None

"""Every shipped method config trains as it stands: each ``configs/*.yaml`` (the methods the
studio offers) and the paper's preset ``configs/paper/``, shrunk to seconds on the reach env,
with its own algorithm, demo terms, schedules and validated deployment."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tests.trainer.reach_env import ENV_ID
from tests.trainer.support import CONFIGS
from trainer.config import TrainerConfig, load_config
from trainer.train import train

pytestmark = pytest.mark.slow  # seconds of training each: make test, not test-fast
SHIPPED = sorted([*CONFIGS.glob("*.yaml"), *(CONFIGS / "paper").glob("*.yaml")])
STEPS = {"ppo": 512, "sac": 300}  # PPO: one rollout of 2 envs x 256 steps


def _shrunk(path: Path) -> TrainerConfig:
    """The config at a few thousand env steps: small rollouts, batches and validation."""
    config = load_config(path, steps=STEPS[load_config(path).trainer_type])
    small: dict = {
        "env.n_envs": 2,
        "checkpoint_interval": 256,
        "validation.checkpoint_every": 256,
        "validation.episodes": 3,
    }
    if config.trainer_type == "ppo":
        small |= {"hyperparameters.n_steps": 256, "hyperparameters.batch_size": 128}
    else:
        small |= {"env.n_envs": 1, "hyperparameters.learning_starts": 100,
                  "hyperparameters.batch_size": 64}  # fmt: skip
    if config.behavioral_cloning is not None:
        small |= {
            "behavioral_cloning.batch_size": 128,
            "behavioral_cloning.samples_per_update": 256,
        }
    if config.jsrl is not None:  # reach episodes last ~7 guided steps: a roll-in of 40 ends them
        small |= {"jsrl.horizon": 2, "jsrl.pretrain_steps": 100}
    if config.demo_anchor is not None and config.demo_anchor.kind == "kl":
        small |= {"demo_anchor.pretrain_steps": 100}  # the frozen BC teacher
    return config.with_overrides(**small)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_every_shipped_config_trains_and_deploys_its_validated_policy(path, demos, tmp_path):
    config = _shrunk(path)
    # the reach demos with sparse rewards (+1 on each episode's last step: Q-filter, AWAC, RLPD)
    rewarded = SimpleNamespace(**vars(demos), rewards=demos.dones.astype(np.float32))
    demo_set = rewarded if config.uses_demos else None
    result = train(config, env=ENV_ID, out_dir=tmp_path, demos=demo_set, progress_bar=False)
    assert result.model.num_timesteps == config.max_steps
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["method"] == config.method == path.stem
    deployed = metrics["deployed"]
    assert deployed["selected"] == "validated" and deployed["validation_episodes"] == 3
    assert (tmp_path / "best" / "policy.safetensors").is_file()
    saved = load_config(tmp_path / "config.yaml")
    assert saved.description == config.description and saved.env.id == ENV_ID

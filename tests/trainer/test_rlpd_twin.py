"""A short RLPD run on twin v2 with demonstrator demos: its deployed policy is data (safetensors
+ policy.json) that the studio's registry loads, bundles and acts with."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from tests.keys import keypair
from tests.trainer.support import CONFIGS
from trainer.config import load_config
from trainer.policies import PolicyRegistry
from trainer.train import train

twin = pytest.importorskip("twin")
from tests.trainer.twin_demos import demonstrator_demos  # noqa: E402

ENV_ID = "avstudio/BinPicking-v2"
ENV_KWARGS = {"pool_size": 4, "fill_cache_dir": None}  # a few fills, in memory only


@pytest.fixture(scope="module")
def v2_demos() -> SimpleNamespace:
    """Demonstrator episodes on v2 with their rewards (RLPD replays them as transitions)."""
    return demonstrator_demos(ENV_ID, ENV_KWARGS, 3, rewards=True)


@pytest.mark.slow
def test_a_short_rlpd_run_on_v2_deploys_a_policy_the_studio_loads(v2_demos, tmp_path):
    config = load_config(CONFIGS / "rlpd.yaml", steps=300).with_overrides(
        **{
            "env.id": ENV_ID,
            "env.kwargs": ENV_KWARGS,
            "hyperparameters.learning_starts": 100,
            "hyperparameters.batch_size": 64,
            "checkpoint_interval": 1000,
        }
    )
    run = tmp_path / "run"
    result = train(config, out_dir=run, demos=v2_demos, progress_bar=False)

    assert result.model.num_timesteps == 300 and result.model._n_updates == 2 * 200
    assert result.model.critic.n_critics == 10
    spec = json.loads((run / "policy.json").read_text())
    assert spec["policy_class"] == "RLPDPolicy" and (run / "policy.safetensors").is_file()

    private, public = keypair()
    trainer_side, studio_side = PolicyRegistry(tmp_path / "a"), PolicyRegistry(tmp_path / "b")
    version = trainer_side.add_run(run).version
    received = studio_side.add_bundle(trainer_side.bundle(version, private), public)
    policy = studio_side.load(received.version)
    obs = np.asarray(v2_demos.obs[:16])
    expected, _ = result.model.predict(obs, deterministic=True)
    assert np.allclose(policy.act(obs), expected, atol=1e-6)
    env = policy.make_env()
    assert env.spec.id == ENV_ID
    env.close()

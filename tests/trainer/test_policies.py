"""PolicyRegistry: versions from runs and bundles, activation, loading, damaged files."""

from __future__ import annotations

import json
import shutil
import zipfile

import numpy as np
import pytest

from tests.trainer.reach_env import ENV_ID, ReachEnv
from tests.trainer.support import small_config
from trainer.policies import (
    PolicyConflictError,
    PolicyDamagedError,
    PolicyError,
    PolicyNotFoundError,
    PolicyRegistry,
)
from trainer.train import train


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train(small_config("rl", steps=512), env=ENV_ID, out_dir=out, progress_bar=False)
    return out


def test_a_run_becomes_a_sortable_version_that_loads_and_acts(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path / "policies")
    info = registry.add_run(run_dir, meta={"source": {"job": "job-1"}})

    assert info.version.startswith("v0001-rl-") and len(info.version) == len("v0001-rl-") + 8
    assert info.method == "rl" and info.source == {"run_dir": str(run_dir), "job": "job-1"}
    assert info.metrics["num_timesteps"] == 512 and info.env_id == ENV_ID
    assert registry.add_run(run_dir).version == info.version  # same weights: same version
    assert registry.active() is None

    registry.activate(info.version)
    assert PolicyRegistry(registry.root).active().version == info.version  # persisted
    assert [i.to_dict()["active"] for i in registry.list()] == [True]

    policy = registry.load()
    assert policy.version == info.version and policy.env_id == ENV_ID
    obs, _ = ReachEnv().reset(seed=3)
    action = policy.act(obs)
    assert action.shape == (3,) and np.array_equal(action, policy.act(obs))  # deterministic
    assert policy.act(np.stack([obs, obs])).shape == (2, 3)
    with pytest.raises(PolicyError, match="observes shape"):
        policy.act(np.zeros(4))
    env = policy.make_env()
    assert env.unwrapped.dense_reward is False


def test_bundles_carry_a_version_to_another_registry(run_dir, tmp_path):
    trainer_side = PolicyRegistry(tmp_path / "a")
    first = trainer_side.add_run(run_dir)
    studio_side = PolicyRegistry(tmp_path / "b")

    received = studio_side.add_bundle(trainer_side.bundle(first.version))
    assert received.version == first.version and received.sha256 == first.sha256
    assert studio_side.add_bundle(trainer_side.bundle(first.version)) == received  # idempotent
    assert studio_side.load(first.version).act(np.zeros(9, np.float32)).shape == (3,)

    same = (run_dir / "policy.zip").read_bytes(), (run_dir / "config.yaml").read_text()
    assert studio_side.add_bytes(*same, {}).version == first.version  # same weights


def test_errors_are_typed_and_say_what_is_wrong(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path)
    with pytest.raises(PolicyNotFoundError, match="unknown policy version 'v0009-x-00000000'"):
        registry.get("v0009-x-00000000")
    with pytest.raises(PolicyNotFoundError, match="no active policy"):
        registry.load()
    with pytest.raises(PolicyError, match="invalid policy version"):
        registry.get("../etc")
    with pytest.raises(PolicyDamagedError, match="not a zip"):
        registry.add_bytes(b"junk", (run_dir / "config.yaml").read_text(), {})
    with pytest.raises(PolicyDamagedError, match="not a policy bundle"):
        registry.add_bundle(b"junk")

    info = registry.add_run(run_dir)
    config = (run_dir / "config.yaml").read_text()
    stranger = tmp_path / "other.zip"
    with zipfile.ZipFile(stranger, "w") as z:
        z.writestr("data", "{}")
    with pytest.raises(PolicyConflictError, match="other weights"):
        registry.add_bytes(stranger.read_bytes(), config, {}, version=info.version)

    folder = registry.path(info.version)
    (folder / "policy.zip").write_bytes(b"PK\x03\x04 damaged")
    with pytest.raises(PolicyDamagedError, match="sha256"):
        registry.load(info.version)
    with pytest.raises(PolicyDamagedError):
        registry.activate(info.version)
    (folder / "meta.json").write_text("{")
    with pytest.raises(PolicyDamagedError, match=r"meta\.json is unreadable"):
        registry.get(info.version)
    assert registry.list() == []  # damaged versions are left out of the list


def test_a_zip_that_is_no_sb3_model_is_refused_on_load(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path)
    fake = tmp_path / "fake.zip"
    with zipfile.ZipFile(fake, "w") as z:
        z.writestr("data", "not json")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    info = registry.add_bytes(fake.read_bytes(), (run_dir / "config.yaml").read_text(), metrics)
    assert info.version.startswith("v0001-rl-")
    with pytest.raises(PolicyDamagedError, match=r"cannot load policy\.zip"):
        registry.load(info.version)


def test_a_policy_of_a_retired_twin_version_is_refused_with_a_reason(run_dir, tmp_path):
    old = tmp_path / "old-run"
    shutil.copytree(run_dir, old)
    config = (old / "config.yaml").read_text()
    (old / "config.yaml").write_text(config.replace(ENV_ID, "avstudio/BinPicking-v0"))
    registry = PolicyRegistry(tmp_path / "registry")
    policy = registry.load(registry.add_run(old).version)
    with pytest.raises(PolicyError, match=r"acts in avstudio/BinPicking-v0.*train a new version"):
        policy.make_env()

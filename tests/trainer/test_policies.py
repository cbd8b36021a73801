"""PolicyRegistry: versions from runs and signed bundles, activation, loading, damaged files,
the old policy.zip form and its conversion."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

from server.cli import app
from server.core.preview import PolicyCache
from tests.keys import keypair
from tests.trainer.reach_env import ENV_ID, ReachEnv
from tests.trainer.support import small_config
from trainer.policies import (
    PolicyBundleError,
    PolicyConflictError,
    PolicyDamagedError,
    PolicyError,
    PolicyLegacyError,
    PolicyNotFoundError,
    PolicyRegistry,
    PolicySignatureError,
)
from trainer.train import load_model, train

SAC = {"learning_starts": 256, "batch_size": 64, "buffer_size": 10_000}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    train(small_config("rl", steps=512), env=ENV_ID, out_dir=out, progress_bar=False)
    return out


@pytest.fixture(scope="module")
def keys():
    return keypair()


def observations(n: int = 64) -> np.ndarray:
    return np.random.default_rng(7).normal(0.0, 2.0, size=(n, 9)).astype(np.float32)


def test_a_run_becomes_a_sortable_version_that_loads_and_acts(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path / "policies")
    info = registry.add_run(run_dir, meta={"source": {"job": "job-1"}})

    assert info.version.startswith("v0001-rl-") and len(info.version) == len("v0001-rl-") + 8
    assert info.method == "rl" and info.source == {"run_dir": str(run_dir), "job": "job-1"}
    assert info.metrics["num_timesteps"] == 512 and info.env_id == ENV_ID
    assert registry.add_run(run_dir).version == info.version  # same weights: same version
    assert registry.active() is None
    stored = sorted(p.name for p in registry.path(info.version).iterdir())
    assert stored == sorted(
        ["policy.safetensors", "policy.json", "config.yaml", "metrics.json", "meta.json"]
    )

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


@pytest.mark.parametrize("trainer_type", ["ppo", "sac"])
def test_a_rebuilt_policy_acts_exactly_as_the_sb3_model_it_came_from(trainer_type, tmp_path):
    extra = {"trainer_type": "sac", "hyperparameters": SAC} if trainer_type == "sac" else {}
    train(small_config("rl", steps=512, **extra), env=ENV_ID, out_dir=tmp_path, progress_bar=False)
    registry = PolicyRegistry(tmp_path / "policies")
    policy = registry.load(registry.add_run(tmp_path).version)
    model = load_model(tmp_path / "policy.zip")  # the SB3 way, from the trainer's own file

    expected, _ = model.predict(observations(), deterministic=True)
    assert type(policy.model).__name__ == ("SACPolicy" if trainer_type == "sac" else
                                           "ActorCriticPolicy")  # fmt: skip
    assert np.array_equal(policy.act(observations()), expected)
    assert np.unique(expected, axis=0).shape[0] > 1  # the batch does not collapse to one action


def test_signed_bundles_carry_a_version_to_another_registry(run_dir, keys, tmp_path):
    private, public = keys
    trainer_side = PolicyRegistry(tmp_path / "a")
    first = trainer_side.add_run(run_dir)
    studio_side = PolicyRegistry(tmp_path / "b")

    bundle = trainer_side.bundle(first.version, private)
    assert "policy.zip" not in zipfile.ZipFile(io.BytesIO(bundle)).namelist()
    received = studio_side.add_bundle(bundle, public)
    assert received.version == first.version and received.sha256 == first.sha256
    assert studio_side.add_bundle(bundle, public) == received  # idempotent
    assert np.array_equal(
        studio_side.load(first.version).act(observations()),
        trainer_side.load(first.version).act(observations()),
    )
    same = (run_dir / "policy.safetensors").read_bytes(), (run_dir / "policy.json").read_text()
    config = (run_dir / "config.yaml").read_text()
    assert studio_side.add_files(*same, config, {}).version == first.version  # same weights


def _rezip(bundle: bytes, change) -> bytes:
    """The bundle's members through `change(name, data) -> [(name, data, compress)]`."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(bundle)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            for name, data, compress in change(info.filename, src.read(info)):
                dst.writestr(zipfile.ZipInfo(name), data, compress_type=compress)
    return out.getvalue()


def test_bundles_that_are_unsigned_foreign_changed_or_carry_code_are_refused(
    run_dir, keys, tmp_path
):
    private, public = keys
    trainer_side = PolicyRegistry(tmp_path / "a")
    version = trainer_side.add_run(run_dir).version
    good = trainer_side.bundle(version, private)
    stored = zipfile.ZIP_STORED
    cases = {
        "unsigned": (
            _rezip(good, lambda n, d: [] if n == "signature.json" else [(n, d, stored)]),
            PolicySignatureError, "unsigned",
        ),
        "foreign key": (
            trainer_side.bundle(version, keypair()[0]), PolicySignatureError, "signed by key",
        ),
        "tampered": (
            _rezip(good, lambda n, d: [(n, d.replace(b"512", b"513") if n == "metrics.json"
                                        else d, stored)]),
            PolicySignatureError, "changed after it was signed",
        ),
        "pickle": (
            _rezip(good, lambda n, d: [(n, d, stored)] + ([("policy.zip", b"PK", stored)]
                                                         if n == "meta.json" else [])),
            PolicyBundleError, "policy.zip",
        ),
        "compressed": (
            _rezip(good, lambda n, d: [(n, d, zipfile.ZIP_DEFLATED)]),
            PolicyBundleError, "compressed",
        ),
        "oversized": (
            _rezip(good, lambda n, d: [(n, d + b"#" * (2 << 20) if n == "config.yaml" else d,
                                        stored)]),
            PolicyBundleError, "at most",
        ),
        "many members": (
            _rezip(good, lambda n, d: [(n, d, stored)] + [(f"x{i}", b"", stored)
                                                        for i in range(50) if n == "meta.json"]),
            PolicyBundleError, "more than 16 members",
        ),
        "junk": (b"junk", PolicyBundleError, "not a policy bundle"),
    }  # fmt: skip
    studio_side = PolicyRegistry(tmp_path / "b")
    for name, (bundle, error, message) in cases.items():
        with pytest.raises(error, match=message):
            studio_side.add_bundle(bundle, public)
        assert studio_side.versions() == [], name
    assert studio_side.add_bundle(good, public).version == version  # the genuine one is fine


def test_errors_are_typed_and_say_what_is_wrong(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path)
    with pytest.raises(PolicyNotFoundError, match="unknown policy version 'v0009-x-00000000'"):
        registry.get("v0009-x-00000000")
    with pytest.raises(PolicyNotFoundError, match="no active policy"):
        registry.load()
    with pytest.raises(PolicyError, match="invalid policy version"):
        registry.get("../etc")
    config = (run_dir / "config.yaml").read_text()
    spec = (run_dir / "policy.json").read_text()
    with pytest.raises(PolicyDamagedError, match=r"not policy\.safetensors"):
        registry.add_files(b"junk", spec, config, {})
    with pytest.raises(PolicyDamagedError, match=r"not policy\.safetensors"):  # a pickle zip
        registry.add_files((run_dir / "policy.zip").read_bytes(), spec, config, {})

    info = registry.add_run(run_dir)
    other = PolicyRegistry(tmp_path / "other")
    train(small_config("rl", steps=512, seed=5), env=ENV_ID, out_dir=tmp_path / "r2",
          progress_bar=False)  # fmt: skip
    stranger = (tmp_path / "r2" / "policy.safetensors").read_bytes()
    with pytest.raises(PolicyConflictError, match="other weights"):
        registry.add_files(stranger, spec, config, {}, version=info.version)
    assert other.versions() == []

    folder = registry.path(info.version)
    (folder / "policy.safetensors").write_bytes(stranger)
    with pytest.raises(PolicyDamagedError, match="sha256"):
        registry.load(info.version)
    with pytest.raises(PolicyDamagedError):
        registry.activate(info.version)
    (folder / "meta.json").write_text("{")
    with pytest.raises(PolicyDamagedError, match=r"meta\.json is unreadable"):
        registry.get(info.version)
    assert registry.list() == []  # damaged versions are left out of the list


def test_weights_that_do_not_fit_the_network_are_refused_on_load(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path)
    config = (run_dir / "config.yaml").read_text()
    narrower = config.replace("hidden_units: 128", "hidden_units: 32")
    assert narrower != config
    spec = (run_dir / "policy.json").read_text()
    info = registry.add_files((run_dir / "policy.safetensors").read_bytes(), spec, narrower, {})
    with pytest.raises(PolicyDamagedError, match="does not fit the network"):
        registry.load(info.version)


def _legacy_version(run_dir, registry: PolicyRegistry, version: str = "v0001-rl-0ld0ld0l"):
    """A version as registries stored them before safetensors: an SB3 policy.zip."""
    folder = registry.root / version
    folder.mkdir()
    for name in ("policy.zip", "config.yaml", "metrics.json"):
        shutil.copy(run_dir / name, folder / name)
    sha = hashlib.sha256((run_dir / "policy.zip").read_bytes()).hexdigest()
    meta = {"version": version, "method": "rl", "env_id": ENV_ID, "sha256": sha}
    (folder / "meta.json").write_text(json.dumps(meta))
    return version


def test_old_zip_versions_are_refused_until_the_convert_command_rewrites_them(run_dir, tmp_path):
    registry = PolicyRegistry(tmp_path / "data" / "policies")
    version = _legacy_version(run_dir, registry)
    assert [i.version for i in registry.list()] == [version]  # listed, so the user sees it
    for call in (registry.load, registry.activate):
        with pytest.raises(PolicyLegacyError, match="avstudio policies convert"):
            call(version)
    with pytest.raises(PolicyLegacyError):
        registry.bundle(version, keypair()[0])
    (registry.root / "active.json").write_text(json.dumps({"version": version}))  # pre-upgrade
    assert PolicyCache(registry).get() is None  # a viser preview shows none, logs why

    result = CliRunner().invoke(app, ["policies", "convert", "--data-dir", str(tmp_path / "data")])
    assert result.exit_code == 0, result.output
    assert f"converted {version}" in result.output
    assert not (registry.path(version) / "policy.zip").exists()
    expected, _ = load_model(run_dir / "policy.zip").predict(observations(), deterministic=True)
    assert np.array_equal(registry.load(version).act(observations()), expected)
    assert PolicyCache(registry).get().version == version
    meta = json.loads((registry.path(version) / "meta.json").read_text())
    assert (
        meta["converted_from"]["policy.zip"]
        == hashlib.sha256((run_dir / "policy.zip").read_bytes()).hexdigest()
    )

    again = CliRunner().invoke(app, ["policies", "convert", "--data-dir", str(tmp_path / "data")])
    assert again.exit_code == 0 and "nothing to convert" in again.output
    missing = CliRunner().invoke(app, ["policies", "convert", "--data-dir", str(tmp_path / "no")])
    assert missing.exit_code == 2 and "does not exist" in missing.output


def test_a_policy_of_a_retired_twin_version_is_refused_with_a_reason(run_dir, tmp_path):
    old = tmp_path / "old-run"
    shutil.copytree(run_dir, old)
    config = (old / "config.yaml").read_text()
    (old / "config.yaml").write_text(config.replace(ENV_ID, "avstudio/BinPicking-v0"))
    registry = PolicyRegistry(tmp_path / "registry")
    policy = registry.load(registry.add_run(old).version)
    with pytest.raises(PolicyError, match=r"acts in avstudio/BinPicking-v0.*train a new version"):
        policy.make_env()

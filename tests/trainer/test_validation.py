"""Validated deployment: the best validation checkpoint is the run's policy, ties to the earlier."""

from __future__ import annotations

import itertools
import json

import gymnasium as gym
import pytest

import twin
from tests.trainer.reach_env import ENV_ID
from tests.trainer.support import small_config
from trainer.evaluate import SEED_RANGES
from trainer.train import train
from trainer.validation import Scenes, select_deployed
from twin.controllers import LineUpController


def _curve(rates: list[float]) -> list[dict]:
    return [{"timesteps": 25_000 * (i + 1), "success_rate": r} for i, r in enumerate(rates)]


def test_selection_picks_the_best_validation_point_and_the_earlier_of_a_tie():
    curve = _curve([0.40, 0.72, 0.91, 0.66, 0.91, 0.88])  # BC ends after 0.91, then it falls
    assert select_deployed(curve)["timesteps"] == 75_000
    assert select_deployed(list(reversed(curve)))["timesteps"] == 75_000  # order of the list
    assert select_deployed(_curve([0.5, 0.5, 0.5]))["timesteps"] == 25_000
    assert select_deployed(_curve([0.1, 0.2, 0.3]))["timesteps"] == 75_000  # still rising
    assert select_deployed([]) is None


def test_the_seed_ranges_keep_training_test_and_validation_apart():
    ranges = sorted(SEED_RANGES.values())
    assert all(a[1] <= b[0] for a, b in itertools.pairwise(ranges))
    assert SEED_RANGES["eval"][0] == 3_000_000  # the test range the controllers' bench uses
    assert SEED_RANGES["validation"][0] >= SEED_RANGES["eval"][1]


@pytest.mark.slow  # seconds of training: make test, not test-fast
def test_a_run_deploys_its_validated_best_and_keeps_the_final_policy(tmp_path):
    config = small_config(
        "rl", steps=3072, **{"validation.checkpoint_every": 512, "validation.episodes": 12}
    )
    result = train(config, env=ENV_ID, out_dir=tmp_path, progress_bar=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    points = metrics["validation"]
    assert [p["timesteps"] for p in points] == list(range(512, 3073, 512))
    assert all(p["n"] == 12 and p["successes"] == round(12 * p["success_rate"]) for p in points)
    best = select_deployed(points)
    deployed = metrics["deployed"]
    assert deployed["selected"] == "validated" and deployed["timesteps"] == best["timesteps"]
    assert deployed["validation_success"] == best["success_rate"]
    assert deployed["validation_episodes"] == 12
    for name in ("policy.safetensors", "policy.json", "policy.zip"):
        assert (tmp_path / name).read_bytes() == (tmp_path / "best" / name).read_bytes()
    assert json.loads((tmp_path / "best/validated.json").read_text()) == best
    assert result.final_path == tmp_path / "final" / "policy.zip" and result.final_path.exists()
    if best["timesteps"] != 3072:  # the final policy is another checkpoint's
        final = (tmp_path / "final/policy.safetensors").read_bytes()
        assert final != (tmp_path / "policy.safetensors").read_bytes()


@pytest.mark.slow  # seconds of training: make test, not test-fast
def test_without_validation_the_final_policy_is_deployed(tmp_path):
    config = small_config("rl", steps=1024, **{"validation.episodes": 0})
    train(config, env=ENV_ID, out_dir=tmp_path, progress_bar=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["validation"] == [] and not (tmp_path / "best").exists()
    assert metrics["deployed"]["selected"] == "final"
    assert metrics["deployed"]["timesteps"] == 1024
    final = (tmp_path / "final/policy.safetensors").read_bytes()
    assert (tmp_path / "policy.safetensors").read_bytes() == final


@pytest.mark.slow  # settles fresh fills
@pytest.mark.parametrize("version", [twin.ENV_ID, twin.ENV_ID_V2])
def test_validation_scenes_are_fresh_fills_replayed_identically(version):
    """Seeds from the validation range; the second play restores the snapshots (same scenes,
    same outcome for a deterministic controller)."""
    env = gym.make(version, pool_size=1, fill_cache_dir=None)
    base = env.unwrapped
    scenes = Scenes(env, "validation", 3)
    controller = LineUpController(base.config.max_translation, base.config.max_rotation)
    first = scenes.play(controller.act, reset=controller.reset)
    assert [e.seed for e in first] == [4_000_000, 4_000_001, 4_000_002]
    assert not base.dense_reward
    fills = {s.fill_seed for s in scenes._snapshots.values()}
    assert len(fills) == 3 and base.pool.get(0).seed not in fills  # not the training pool
    assert scenes.play(controller.act, reset=controller.reset) == first
    env.close()


@pytest.mark.slow  # seconds of training: make test, not test-fast
def test_the_registered_version_is_the_validated_one_with_its_figure(tmp_path):
    """What the trainer service does with a finished job's run (`_finish`)."""
    from trainer.policies import PolicyRegistry
    from trainer.service import _deployed

    run = tmp_path / "run"
    config = small_config(
        "rl", steps=2048, **{"validation.checkpoint_every": 1024, "validation.episodes": 6}
    )
    train(config, env=ENV_ID, out_dir=run, progress_bar=False)
    deployed = _deployed(run)
    registry = PolicyRegistry(tmp_path / "policies")
    info = registry.add_run(run, meta={"source": {"job": "j1"}, "deployed": deployed})
    folder = registry.root / info.version
    assert (folder / "policy.safetensors").read_bytes() == (
        run / "best/policy.safetensors"
    ).read_bytes()
    meta = json.loads((folder / "meta.json").read_text())
    assert meta["deployed"] == deployed and deployed["selected"] == "validated"
    assert info.metrics["deployed_step"] == deployed["timesteps"] in (1024, 2048)
    assert info.metrics["validation_success"] == deployed["validation_success"]
    assert info.metrics["validation_episodes"] == 6


@pytest.mark.slow  # seconds of training: make test, not test-fast
def test_a_resumed_run_keeps_its_earlier_validation_points_and_best(tmp_path):
    every = {"validation.checkpoint_every": 512, "validation.episodes": 8}
    train(small_config("rl", steps=1024, **every), env=ENV_ID, out_dir=tmp_path,
          progress_bar=False)  # fmt: skip
    first = json.loads((tmp_path / "metrics.json").read_text())["validation"]
    train(small_config("rl", steps=2048, **every), env=ENV_ID, out_dir=tmp_path,
          progress_bar=False, resume=True)  # fmt: skip
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    points = metrics["validation"]
    assert points[:2] == first and [p["timesteps"] for p in points] == [512, 1024, 1536, 2048]
    assert metrics["deployed"]["timesteps"] == select_deployed(points)["timesteps"]
    best = json.loads((tmp_path / "best/validated.json").read_text())
    assert best == select_deployed(points)

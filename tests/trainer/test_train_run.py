"""`train()` and `avstudio train` end to end on the reach env: outputs, schedule, resume, CLI."""

from __future__ import annotations

import json

import pytest
import torch as th
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from typer.testing import CliRunner

from tests.trainer.reach_env import ENV_ID
from tests.trainer.support import CONFIGS, DenseLog, small_config
from trainer.cli import app
from trainer.config import load_config
from trainer.demos import save_npz
from trainer.train import load_model, train


@pytest.mark.parametrize("method", ["rl", "rl_il", "ref"])
def test_each_method_trains_end_to_end(method, demos, tmp_path):
    config = small_config(method, steps=2048)
    dense = DenseLog()
    result = train(
        config, env=ENV_ID, out_dir=tmp_path, demos=demos, progress_bar=False, callbacks=[dense]
    )

    assert result.model.num_timesteps == 2048
    assert (tmp_path / "policy.zip").is_file()
    saved = load_config(tmp_path / "config.yaml")
    assert saved.max_steps == 2048 and saved.env.id == ENV_ID and saved.method == method
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["method"] == method and metrics["num_timesteps"] == 2048
    assert [p["timesteps"] for p in metrics["curve"]] == list(range(512, 2049, 512))
    assert all(0 <= p["success_rate"] <= 1 and p["episodes"] > 0 for p in metrics["curve"])

    switch = round(2 * 2048 / 3)  # dense shaping for the first two thirds
    assert all(all(flags) for steps, flags in dense.log if steps < switch)
    assert all(not any(flags) for steps, flags in dense.log if steps >= switch)

    policy = load_model(tmp_path / "policy.zip")
    assert policy.predict(demos.obs[:3], deterministic=True)[0].shape == (3, 3)

    tags = set()
    for events in (tmp_path / "tb").rglob("events.out.tfevents.*"):
        tags |= set(EventAccumulator(str(events)).Reload().Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/dense_reward"} <= tags
    if method != "rl":
        assert {
            "bc/loss",
            "bc/lr",
            "gail/loss",
            "gail/expert_acc",
            "gail/policy_acc",
            "gail/reward",
        } <= tags


def test_ppo_runs_never_exceed_their_step_budget(tmp_path):
    config = small_config("rl", steps=2748)  # 5.4 rollouts of 2 envs × 256 steps
    result = train(config, env=ENV_ID, out_dir=tmp_path, progress_bar=False)
    assert result.model.num_timesteps == 5 * 512  # the last whole rollout that fits


def test_sac_variant_trains_end_to_end(demos, tmp_path):
    sac = {"learning_starts": 256, "batch_size": 64, "buffer_size": 10_000}
    bc = {"strength": 0.2, "samples_per_update": 64, "num_epoch": 1, "batch_size": 64, "steps": 0}
    gail = small_config("ref").reward_signals.gail.model_dump(exclude={"num_epoch"})  # PPO-only
    config = small_config(
        "ref",
        steps=512,
        trainer_type="sac",
        hyperparameters=sac,
        behavioral_cloning=bc,
        **{"reward_signals.gail": gail},
    )
    result = train(config, env=ENV_ID, out_dir=tmp_path, demos=demos, progress_bar=False)
    assert type(result.model).__name__ == "HybridSAC" and result.model.num_timesteps == 512
    assert result.model.bc.n_updates > 0 and result.metrics["curve"]
    assert type(load_model(tmp_path / "policy.zip")).__name__ == "HybridSAC"


def test_same_seed_same_training(demos, tmp_path):
    config = small_config("ref", steps=1024)
    a = train(config, env=ENV_ID, out_dir=tmp_path / "a", demos=demos, seed=4, progress_bar=False)
    b = train(config, env=ENV_ID, out_dir=tmp_path / "b", demos=demos, seed=4, progress_bar=False)
    strip = [{k: v for k, v in p.items() if k != "wall_time_s"} for p in a.metrics["curve"]]
    assert strip == [{k: v for k, v in p.items() if k != "wall_time_s"} for p in b.metrics["curve"]]
    for x, y in zip(a.model.policy.parameters(), b.model.policy.parameters(), strict=True):
        assert th.equal(x, y)


def test_resume_continues_from_the_newest_checkpoint(demos, tmp_path):
    config = small_config("ref", steps=3072, checkpoint_interval=1024)
    config = config.with_overrides(**{"behavioral_cloning.steps_fraction": 0.0})  # BC throughout
    first = train(
        config.with_overrides(max_steps=2048),
        env=ENV_ID,
        out_dir=tmp_path,
        demos=demos,
        progress_bar=False,
    )
    bc_updates = first.model.bc.n_updates
    assert (tmp_path / "checkpoints" / "step_0000002048.zip").is_file()

    resumed = train(
        config, env=ENV_ID, out_dir=tmp_path, demos=demos, resume=True, progress_bar=False
    )
    assert resumed.model.num_timesteps == 3072
    assert resumed.model.bc.n_updates == bc_updates + 2  # two more rollouts after step 2048
    assert [p["timesteps"] for p in resumed.metrics["curve"]] == list(range(512, 3073, 512))


def test_training_with_il_but_no_demos_is_refused(tmp_path):
    with pytest.raises(ValueError, match="pass demos"):
        train(small_config("rl_il"), env=ENV_ID, out_dir=tmp_path, progress_bar=False)


def _small_rl_il_yaml(tmp_path, demos_selection=None):
    data = yaml.safe_load((CONFIGS / "rl_il.yaml").read_text())
    data["hyperparameters"] |= {"n_steps": 256, "batch_size": 128}
    data["behavioral_cloning"] |= {"batch_size": 128, "samples_per_update": 256}
    if demos_selection is not None:
        data["demos"] = demos_selection
    path = tmp_path / "rl_il.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _cli(*args: str):
    return CliRunner().invoke(app, ["train", *args])


def test_cli_trains_on_demos_from_a_file(demos, tmp_path):
    save_npz(tmp_path / "demos.npz", demos)
    config = str(_small_rl_il_yaml(tmp_path))
    out = tmp_path / "run"
    result = _cli(
        "--config",
        config,
        "--steps",
        "1024",
        "--seed",
        "1",
        "--env",
        ENV_ID,
        "--n-envs",
        "2",
        "--out",
        str(out),
        "--demos",
        str(tmp_path / "demos.npz"),
        "--json",
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["method"] == "rl_il" and summary["num_timesteps"] == 1024
    assert (out / "policy.zip").is_file()


def test_cli_reads_the_configs_demo_selection_from_the_store(tmp_path):
    from demos_store import DemoStore
    from demos_store.synthetic import synthetic_episode

    store = DemoStore(tmp_path / "data")
    for i in range(4):  # reach-env shaped episodes; two accepted VR, one pending, one AV
        mode, status = [
            ("vr", "accepted"),
            ("vr", "accepted"),
            ("vr", "pending"),
            ("av", "accepted"),
        ][i]
        store.put(synthetic_episode(20, obs_dim=9, act_dim=3, seed=i, mode=mode, status=status))
    store.close()
    config = str(_small_rl_il_yaml(tmp_path, [{"mode": "vr", "status": "accepted", "limit": 2}]))
    common = (
        "--steps",
        "512",
        "--env",
        ENV_ID,
        "--n-envs",
        "2",
        "--data",
        str(tmp_path / "data"),
        "--json",
    )
    result = _cli("--config", config, "--out", str(tmp_path / "run"), *common)
    assert result.exit_code == 0, result.output

    too_many = str(_small_rl_il_yaml(tmp_path, [{"mode": "vr", "status": "accepted", "limit": 3}]))
    result = _cli("--config", too_many, "--out", str(tmp_path / "run2"), *common)
    assert (
        result.exit_code == 2
        and "needs 3 accepted VR demos (you have 2: record 1 more)" in result.output
    )


def test_cli_reports_config_errors_and_missing_demos(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("method: x\nhyperparameters: {n_stepz: 3}\n")
    result = _cli("--config", str(bad))
    assert result.exit_code == 2 and "hyperparameters.n_stepz: unknown key" in result.output
    result = _cli("--config", str(CONFIGS / "ref.yaml"), "--data", str(tmp_path / "none"))
    assert result.exit_code == 2 and "does not exist: pass --data DIR" in result.output
    result = _cli("--config", str(CONFIGS / "ref.yaml"), "--demos", str(tmp_path / "none.npz"))
    assert result.exit_code == 2 and "no such file" in result.output
    assert result.stdout == "" and result.stderr.strip().count("\n") == 0  # one line, stderr

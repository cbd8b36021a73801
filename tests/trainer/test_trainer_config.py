"""Method configs: the paper's three methods, their proportions, and errors that name the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from tests.trainer.support import CONFIGS
from trainer.config import ConfigError, dump_config, load_config, validate_config


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "method.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return path


def _base(**changes) -> dict:
    data = yaml.safe_load((CONFIGS / "ref.yaml").read_text())
    for key, value in changes.items():
        *parents, leaf = key.split(".")
        node = data
        for part in parents:
            node = node[part]
        node[leaf] = value
    return data


def test_the_three_methods_keep_the_papers_proportions_at_any_length():
    for steps in (30_000, 3_000_000):
        rl, rl_il, ref = (
            load_config(CONFIGS / f"{m}.yaml", steps=steps) for m in ("rl", "rl_il", "ref")
        )
        assert rl.hyperparameters == rl_il.hyperparameters == ref.hyperparameters
        assert rl.network_settings == rl_il.network_settings == ref.network_settings
        assert rl.bc_settings() is None and rl.gail_settings() is None and rl.demos == []
        for il in (rl_il, ref):
            assert il.bc_settings().strength == 0.2
            assert il.bc_settings().steps == round(steps / 3)
            # the paper's 0.1 makes the always-positive GAIL reward outweigh a grasp in this
            # twin (survival bias, see configs/rl_il.yaml): both IL methods use 0.01
            assert il.gail_settings().strength == 0.01
        for method in (rl, rl_il, ref):
            assert method.dense_reward.switch_step(steps) == round(2 * steps / 3)
            assert method.max_steps == steps
    assert [(d.mode, d.fault, d.limit) for d in rl_il.demos] == [("vr", False, 350)]
    assert [(d.mode, d.fault, d.limit) for d in ref.demos] == [
        ("vr", False, 100),
        ("av", True, 250),
    ]
    assert all(d.status == "accepted" for d in rl_il.demos + ref.demos)


def test_dump_and_load_round_trip(tmp_path):
    config = load_config(CONFIGS / "ref.yaml", steps=12_345, seed=7)
    dump_config(config, tmp_path / "config.yaml")
    assert load_config(tmp_path / "config.yaml") == config


@pytest.mark.parametrize(
    ("data", "key", "message"),
    [
        (_base(learning_rat=1e-3), "learning_rat", "unknown key"),
        (_base(**{"hyperparameters.n_step": 3}), "hyperparameters.n_step", "unknown key"),
        (
            _base(**{"behavioral_cloning.strenght": 0.2}),
            "behavioral_cloning.strenght",
            "unknown key",
        ),
        (
            _base(**{"hyperparameters.batch_size": "big"}),
            "hyperparameters.batch_size",
            "valid integer",
        ),
        (
            _base(**{"reward_signals.gail.strength": -1}),
            "reward_signals.gail.strength",
            "greater than or equal",
        ),
        (_base(**{"demos": [{"mode": "ar"}]}), "demos.0.mode", "'vr', 'av' or 'rollout'"),
        (_base(**{"env.n_envs": 0}), "env.n_envs", "greater than or equal to 1"),
        (_base(trainer_type="sac"), "hyperparameters.n_steps", "unknown key"),
    ],
)
def test_bad_keys_and_types_name_the_key(tmp_path, data, key, message):
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, data))
    assert f"{key}: " in str(info.value) and message in str(info.value)
    assert str(tmp_path / "method.yaml") in str(info.value)


@pytest.mark.parametrize(
    ("changes", "key", "message"),
    [
        (
            {"behavioral_cloning.steps_fraction": None, "behavioral_cloning.steps": 2_000_000},
            "behavioral_cloning.steps",
            "beyond the run",
        ),
        (
            {"dense_reward.until_fraction": None, "dense_reward.until_step": 5_000_000},
            "dense_reward.until_step",
            "beyond the run",
        ),
        (
            {"behavioral_cloning.steps_fraction": 1.5},
            "behavioral_cloning.steps_fraction",
            "less than or equal to 1",
        ),
        ({"behavioral_cloning.steps": 10}, "behavioral_cloning", "either steps or steps_fraction"),
        ({"reward_signals.gail.gamma": 0.9}, "reward_signals.gail.gamma", "one value head"),
        (
            {"trainer_type": "sac", "hyperparameters": {"learning_starts": 500_000}},
            "behavioral_cloning.steps",
            "before SAC's learning_starts",
        ),
        (
            {"trainer_type": "sac", "hyperparameters": {}, "reward_signals.gail.num_epoch": 2},
            "reward_signals.gail.num_epoch",
            "PPO only",
        ),
        ({"demos": []}, "demos", "need a demo selection"),
        (
            {"hyperparameters.batch_size": 100_000},
            "hyperparameters.batch_size",
            "exceeds a rollout",
        ),
    ],
)
def test_impossible_schedules_and_contradictions_are_refused(tmp_path, changes, key, message):
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, _base(**changes)))
    assert f"{key}: " in str(info.value) and message in str(info.value)


def test_steps_override_is_checked_against_absolute_schedules(tmp_path):
    path = _write(
        tmp_path,
        _base(**{"behavioral_cloning.steps_fraction": None, "behavioral_cloning.steps": 50_000}),
    )
    assert load_config(path).bc_settings().steps == 50_000
    with pytest.raises(
        ConfigError, match=r"behavioral_cloning\.steps: 50000 is beyond the run \(max_steps 10000\)"
    ):
        load_config(path, steps=10_000)


def test_unreadable_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(_write(tmp_path, "method: [unclosed"))
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(_write(tmp_path, "- just\n- a list\n"))
    with pytest.raises(ConfigError, match="method: required key is missing"):
        validate_config({})


@pytest.mark.parametrize("folder", [CONFIGS, CONFIGS / "paper"])
def test_every_preset_loads_and_opens_with_a_one_line_description(folder):
    for method in ("rl", "rl_il", "ref"):
        path = folder / f"{method}.yaml"
        first = path.read_text().splitlines()[0]
        assert first.startswith("# ") and len(first) > 20
        config = load_config(path)
        assert config.method == method and config.validation.enabled
        assert config.validation.checkpoint_every == 50_000


def test_the_paper_preset_differs_from_the_defaults_only_in_mlagents_gail():
    for method in ("rl", "rl_il", "ref"):
        default = load_config(CONFIGS / f"{method}.yaml").model_dump()
        paper = load_config(CONFIGS / "paper" / f"{method}.yaml").model_dump()
        if method == "rl":
            assert paper == default
            continue
        gail, paper_gail = (
            default["reward_signals"].pop("gail"),
            paper["reward_signals"].pop("gail"),
        )
        assert paper == default
        assert (gail["absorbing"], gail["time_feature"]) == (True, False)
        assert (paper_gail["absorbing"], paper_gail["time_feature"]) == (False, True)
        assert {k: v for k, v in gail.items() if k not in ("absorbing", "time_feature")} == {
            k: v for k, v in paper_gail.items() if k not in ("absorbing", "time_feature")
        }

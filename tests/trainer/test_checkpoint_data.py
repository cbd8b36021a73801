"""Checkpoints as data (`trainer.checkpoint_data`): what a Ray node ships instead of an SB3 zip.

A model trained on the reach env (PPO + BC, so the IL modules and their optimizer travel too)
is turned into safetensors + JSON, rebuilt into a local zip on the "other" side, and the
rebuilt model holds exactly the same tensors and step count; a run resumes from it to its
full length. Damaged or foreign files are refused with `CheckpointDataError`.
"""

from __future__ import annotations

import json
import shutil

import pytest
import torch as th
from safetensors.torch import load as load_tensors

from tests.trainer.support import REACH_ENV, small_config
from trainer.checkpoint_data import (
    STATE,
    WEIGHTS,
    CheckpointDataError,
    checkpoint_files,
    read_checkpoint,
    restore_zip,
)
from trainer.train import load_model, train

# real processes and training, not the unit tier (tests/conftest.py: make test, not test-fast)
pytestmark = [pytest.mark.process, pytest.mark.slow]


def _config(steps: int):
    return small_config("rl_il", steps, **{"env.id": REACH_ENV, "checkpoint_interval": 512})


def _tensors(params: dict, prefix: str = "") -> dict[str, th.Tensor]:
    out = {}
    for key, value in params.items():
        if isinstance(value, th.Tensor):
            out[f"{prefix}{key}"] = value
        elif isinstance(value, dict):
            out |= _tensors(value, f"{prefix}{key}/")
        elif isinstance(value, list):
            out |= _tensors(dict(enumerate(value)), f"{prefix}{key}/")
    return out


@pytest.fixture(scope="module")
def trained(tmp_path_factory, demos):
    out = tmp_path_factory.mktemp("ckpt") / "run"
    result = train(_config(1024), out_dir=out, demos=demos, progress_bar=False)
    return result, out


def test_a_checkpoint_travels_as_data_and_rebuilds_the_same_model(trained, demos, tmp_path):
    result, _ = trained
    files = checkpoint_files(result.model)
    assert set(files) == {WEIGHTS, STATE}
    state = json.loads(files[STATE])  # plain JSON and safetensors: nothing to unpickle
    assert state["num_timesteps"] == result.model.num_timesteps == 1024
    assert load_tensors(files[WEIGHTS])
    step = restore_zip(files, _config(1024), demos, tmp_path / "step.zip")
    assert step == 1024
    rebuilt = load_model(tmp_path / "step.zip", demos=demos)
    assert rebuilt.num_timesteps == 1024
    before, after = _tensors(result.model.get_parameters()), _tensors(rebuilt.get_parameters())
    assert set(before) == set(after) and any("bc" in k for k in before)
    assert all(th.equal(before[k], after[k]) for k in before)


def test_a_run_resumes_from_a_rebuilt_checkpoint(trained, demos, tmp_path):
    _, out = trained
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(out / "metrics.json", run / "metrics.json")
    files = checkpoint_files(load_model(out / "checkpoints" / "step_0000000512.zip", demos=demos))
    restore_zip(files, _config(2048), demos, run / "checkpoints" / "step_0000000512.zip")
    resumed = train(_config(2048), out_dir=run, demos=demos, resume=True, progress_bar=False)
    assert resumed.model.num_timesteps == 2048
    curve = json.loads((run / "metrics.json").read_text())["curve"]
    assert curve[0]["timesteps"] <= 512 < curve[-1]["timesteps"] == 2048


@pytest.mark.parametrize(
    "files",
    [
        {},
        {STATE: b"not json", WEIGHTS: b""},
        {STATE: json.dumps({"kind": "other", "version": 1}).encode(), WEIGHTS: b"\0" * 8},
    ],
)
def test_damaged_or_foreign_checkpoints_are_refused(files):
    with pytest.raises(CheckpointDataError):
        read_checkpoint(files)

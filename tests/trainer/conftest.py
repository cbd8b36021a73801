"""Shared fixtures of the trainer tests: expert demos on the tiny reach env, small configs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch as th
from reach_env import record_demos
from stable_baselines3.common.callbacks import BaseCallback

from trainer.config import TrainerConfig, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(autouse=True)
def _one_torch_thread():
    """Small MLPs on shared cores: one thread is faster and keeps runs comparable."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="session")
def demos():
    """~60 scripted expert episodes on the reach env (a few hundred steps)."""
    return record_demos(60, seed=0)


def small_config(method: str, steps: int = 2048, **overrides) -> TrainerConfig:
    """A method config shrunk to seconds: 2 envs, 256-step rollouts, small BC epochs."""
    config = load_config(CONFIGS / f"{method}.yaml", steps=steps)
    small = {
        "env.n_envs": 2,
        "hyperparameters.n_steps": 256,
        "hyperparameters.batch_size": 128,
        "checkpoint_interval": 1024,
    }
    if config.behavioral_cloning is not None:
        small |= {
            "behavioral_cloning.batch_size": 128,
            "behavioral_cloning.samples_per_update": 256,
        }
    return config.with_overrides(**(small | overrides))


class DenseLog(BaseCallback):
    """Records (env steps, dense flag of every env) after each step."""

    def __init__(self) -> None:
        super().__init__()
        self.log: list[tuple[int, list[bool]]] = []

    def _on_step(self) -> bool:
        self.log.append((self.num_timesteps, self.training_env.get_attr("dense_reward")))
        return True

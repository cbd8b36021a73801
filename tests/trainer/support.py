"""Helpers of the trainer tests: configs and service jobs shrunk to seconds, a dense-flag log."""

from __future__ import annotations

from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from trainer.config import TrainerConfig, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
REACH_ENV = "tests.trainer.reach_env:avstudio-test/Reach-v0"  # importable by a worker process
# job overrides that make a trainer-service job take seconds on the reach env
SMALL = {
    "env.id": REACH_ENV,
    "env.n_envs": 2,
    "hyperparameters.n_steps": 256,
    "hyperparameters.batch_size": 128,
    "checkpoint_interval": 512,
}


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

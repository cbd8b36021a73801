"""Helpers of the trainer tests: configs and service jobs shrunk to seconds, a dense-flag log,
the trainer service as a process and its worker processes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback

from tests.polling import scaled
from trainer.config import TrainerConfig, load_config
from trainer.worker_process import worker_run_dir

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "configs"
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


class Service:
    """`python -m trainer.service_cli` in its own process; its ready line is `self.ready`."""

    def __init__(
        self, data: Path, endpoint: str, log: Path, extra_args: tuple[str, ...] = (), **env: str
    ) -> None:
        self.log = open(log, "a")  # noqa: SIM115 (closed in stop/kill)
        self.proc = subprocess.Popen(
            [
                sys.executable, "-m", "trainer.service_cli", "--data-dir", str(data),
                "--zenoh-connect", endpoint, "--resync-s", "0.5", "--log-level", "WARNING",
                *extra_args,
            ],
            stdout=subprocess.PIPE, stderr=self.log, text=True, cwd=REPO,
            env=dict(os.environ, PYTHONPATH=str(REPO), **env),
        )  # fmt: skip
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"service exited with {self.proc.wait()}: see {log}")
        self.ready = json.loads(line)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(scaled(10))
        self.log.close()

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(scaled(30))
        self.log.close()


def workers_of(pid: int) -> list[int]:
    """The training worker processes a service started (its direct children)."""
    tasks = Path(f"/proc/{pid}/task").glob("*/children")  # each thread's own children
    children = [int(c) for task in tasks for c in task.read_text().split()]
    return [c for c in children if worker_run_dir(c) is not None]


def workers_under(data: Path) -> list[int]:
    """Every live training worker process of a service data folder, whoever its parent is."""
    pids = [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()]
    root = data.resolve()
    return [
        p for p in pids
        if (run := worker_run_dir(p)) is not None and run.resolve().is_relative_to(root)
        and not _zombie(p)
    ]  # fmt: skip


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] in "ZX"
    except OSError:
        return True

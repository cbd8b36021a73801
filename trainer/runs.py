"""Training runs of the experiment in spawned worker processes, reused when already done.

`RunPool.submit` queues K runs of one method (seeds 0..K-1) on a `ProcessPoolExecutor` whose
workers are spawned (never forked: torch threads and SQLite handles are not fork-safe), one torch
thread each, so W workers use W cores. Each worker sends its env steps after every rollout;
`RunPool.wait` turns them into a rich progress bar. `train_job` reuses a run whose
`config.yaml` equals the one asked for, resumes an interrupted run of the same method, seed
and length from its newest checkpoint, and starts any other from scratch. With
`eval_episodes`, the worker then scores the run's deployed and final policies on the test
scenes (`trainer.scoring.score_run`), so the evaluations run in parallel too.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue as queue_mod
import shutil
from concurrent.futures import Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import torch as th
from rich.progress import Progress
from stable_baselines3.common.callbacks import BaseCallback

from trainer.config import TrainerConfig, dump_config, load_config
from trainer.demos import from_store
from trainer.evaluate import final_value
from trainer.scoring import file_hash, score_run
from trainer.train import train

_QUEUE: Any = None


def init_worker(progress_queue: Any, parent: int | None = None) -> None:
    """Runs once in each worker: where to report, one torch thread (W workers, W cores), and
    exit when the experiment's process is gone (a SIGTERM or SIGKILL of it would otherwise
    leave its workers training on, unseen, until their runs end)."""
    global _QUEUE
    _QUEUE = progress_queue
    th.set_num_threads(1)
    if parent is not None:
        from trainer.service_worker import watch_parent

        watch_parent(parent)


class _ReportProgress(BaseCallback):
    """Sends (method, seed, env steps) to the parent after every rollout."""

    def __init__(self, method: str, seed: int) -> None:
        super().__init__()
        self.key = (method, seed)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        if _QUEUE is not None:
            _QUEUE.put((*self.key, int(self.num_timesteps)))


def _run_state(run_dir: Path, config: TrainerConfig) -> str:
    """'done' (same config, finished), 'resume' (same run, interrupted) or 'fresh'."""
    if (run_dir / "config.yaml").exists():
        probe = run_dir / ".config.check.yaml"
        dump_config(config, probe)
        same = probe.read_text() == (run_dir / "config.yaml").read_text()
        probe.unlink()
        return "done" if same and (run_dir / "policy.zip").exists() else "fresh"
    try:
        meta = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return "fresh"
    same = (meta.get("method"), meta.get("seed"), meta.get("max_steps")) == (
        config.method,
        config.seed,
        config.max_steps,
    )
    return "resume" if same and any((run_dir / "checkpoints").glob("step_*.zip")) else "fresh"


def train_job(
    job: dict[str, Any], demos: Any = None, callbacks: list[BaseCallback] | None = None
) -> dict[str, Any]:
    """One training run in a worker: reuse, resume or train from scratch. `demos` (else read
    from the store `job["data"]`) and `callbacks` come from the Ray backend."""
    config = load_config(job["config"], seed=job["seed"])
    run_dir = Path(job["run_dir"])
    state = _run_state(run_dir, config)
    if state == "done":
        metrics = json.loads((run_dir / "metrics.json").read_text())
    else:
        if state == "fresh" and run_dir.exists():
            shutil.rmtree(run_dir)
        if demos is None and config.uses_demos:
            demos = from_store(job["data"], config.demos)
        metrics = train(
            config,
            out_dir=run_dir,
            demos=demos,
            resume=state == "resume",
            progress_bar=False,
            torch_threads=1,
            device=job.get("device", "cpu"),  # "cuda" for a Ray task given a GPU
            callbacks=callbacks or [_ReportProgress(job.get("task", config.method), config.seed)],
        ).metrics
    policy = run_dir / "policy.zip"
    test = None
    if job.get("eval_episodes"):
        scored = score_run(run_dir, config.env.id, dict(config.env.kwargs), job["eval_episodes"])
        test = {k: _without_episodes(scored[k]) for k in ("deployed", "final")}
    return {
        "method": config.method,
        "task": job.get("task", config.method),
        "budget": config.max_steps,
        "seed": config.seed,
        "run_dir": str(run_dir),
        "policy": str(policy),
        "policy_version": policy_version(config.method, config.seed, policy),
        "num_timesteps": int(metrics["num_timesteps"]),
        "final_success": final_value(metrics, "success_rate"),
        "final_reward": final_value(metrics, "reward_mean"),
        "final_length": final_value(metrics, "length_mean"),
        "wall_time_s": metrics.get("wall_time_s"),
        "cpu_time_s": metrics.get("cpu_time_s"),
        "fps": metrics.get("fps"),
        "reused": state == "done",
        "bc_steps": metrics.get("bc_steps"),
        "dense_until": metrics.get("dense_until"),
        "validation": metrics.get("validation", []),
        "deployed": metrics.get("deployed"),
        "test": test,
    }


def _without_episodes(evaluation: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in evaluation.items() if k != "episodes"}


def policy_version(method: str, seed: int, policy: Path) -> str:
    """Names a trained policy by run and content, so faults know which policy failed."""
    return f"{method}/seed-{seed}@{file_hash(policy)}"


class RunPool:
    """`workers` spawned training processes; their reports advance `progress`."""

    def __init__(self, workers: int, progress: Progress) -> None:
        ctx = mp.get_context("spawn")
        self.reports = ctx.Queue()
        self.pool = ProcessPoolExecutor(
            workers, mp_context=ctx, initializer=init_worker, initargs=(self.reports, os.getpid())
        )
        self.progress = progress
        self.tasks: dict[str, Any] = {}
        self.seen: dict[tuple[str, int], int] = {}

    def close(self) -> None:
        """Wait for running jobs, drop queued ones (after a failure) and end the workers."""
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.reports.close()

    def submit(
        self,
        method: str,
        config: Path,
        steps: int,
        k: int,
        out: Path,
        eval_episodes: int = 0,
        folder: str | None = None,
    ) -> list[Future]:
        """Queue runs of seeds 0..k-1 of one config into `out/runs/<folder>/seed-<k>`
        (`folder`: default the method), each scored on `eval_episodes` test scenes."""
        folder = folder or method
        self.tasks[folder] = self.progress.add_task(f"train {folder} ({k} runs)", total=k * steps)
        jobs = [
            {"config": str(config), "seed": seed, "data": str(out / "data"),
             "run_dir": str(out / "runs" / folder / f"seed-{seed}"),
             "eval_episodes": eval_episodes, "task": folder}
            for seed in range(k)
        ]  # fmt: skip
        return [self.pool.submit(train_job, job) for job in jobs]

    def _advance(self, task: str, seed: int, steps: int) -> None:
        delta = steps - self.seen.get((task, seed), 0)
        self.seen[(task, seed)] = steps
        if delta > 0 and task in self.tasks:
            self.progress.advance(self.tasks[task], delta)

    def wait(self, futures: list[Future]) -> list[dict[str, Any]]:
        """The runs' results, in order, updating the bars meanwhile; a failed run raises."""
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5)
            for future in done:
                result = future.result()  # a failed run stops the experiment here
                self._advance(result["task"], result["seed"], result["num_timesteps"])
            while True:
                try:
                    self._advance(*self.reports.get_nowait())
                except queue_mod.Empty:
                    break
        return [f.result() for f in futures]

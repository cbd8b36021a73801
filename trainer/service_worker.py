"""One training job in a spawned worker process of the trainer service.

`run_job(job, reports)` resolves the job's config, builds its demos from the service's store,
trains into the job's run folder (resuming from the newest checkpoint there, if a crash cut an
earlier attempt short) and puts report dicts on `reports`:

    {"job": id, "event": "progress", "step", "total", "mean_reward", "success", "eta_s", "fps"}
    {"job": id, "event": "done", "run_dir": ...}
    {"job": id, "event": "failed", "error": "..."}

The worker dies with the service (Linux `PR_SET_PDEATHSIG`, and a watchdog on the parent pid),
and holds an exclusive lock on its run folder, so a restarted service never has two workers
writing the same run.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

PR_SET_PDEATHSIG = 1


def _finite(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return round(value, 6) if math.isfinite(value) else None


class ReportProgress(BaseCallback):
    """Puts the step, reward, success estimate and ETA on the queue, at most `every_s` apart."""

    def __init__(self, job_id: str, total: int, reports: Any, every_s: float = 0.5) -> None:
        super().__init__()
        self.job_id, self.total, self.reports, self.every_s = job_id, total, reports, every_s
        self._last = 0.0
        self._start_time = 0.0
        self._start_step = 0

    def _on_training_start(self) -> None:
        self._start_time = time.monotonic()
        self._start_step = int(self.num_timesteps)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            self.report(now)

    def _on_training_end(self) -> None:
        self.report(time.monotonic())

    def report(self, now: float) -> None:
        step = int(self.num_timesteps)
        elapsed = max(now - self._start_time, 1e-9)
        fps = (step - self._start_step) / elapsed
        rewards = [e["r"] for e in self.model.ep_info_buffer or []]
        successes = list(getattr(self.model, "ep_success_buffer", None) or [])
        self.reports.put(
            {
                "job": self.job_id,
                "event": "progress",
                "step": step,
                "total": self.total,
                "mean_reward": _finite(sum(rewards) / len(rewards)) if rewards else None,
                "success": _finite(sum(successes) / len(successes)) if successes else None,
                "fps": _finite(fps),
                "eta_s": _finite(max(self.total - step, 0) / fps) if fps > 0 else None,
            }
        )


def _die_with_parent() -> None:
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_job(job: dict[str, Any], reports: Any) -> None:
    """Entry point of the worker process (module level, so `spawn` can import it)."""
    _die_with_parent()
    job_id = job["id"]
    try:
        run_dir = Path(job["run_dir"])
        run_dir.mkdir(parents=True, exist_ok=True)
        with open(run_dir / ".worker.lock", "a+") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # an orphan of a killed service holds it until gone
            _train(job, run_dir, reports)
    except BaseException as exc:
        reports.put({"job": job_id, "event": "failed", "error": f"{type(exc).__name__}: {exc}"})
        raise SystemExit(1) from None
    reports.put({"job": job_id, "event": "done", "run_dir": str(run_dir)})


def _train(job: dict[str, Any], run_dir: Path, reports: Any) -> None:
    import torch as th

    from trainer.demos import from_store
    from trainer.jobs import JobSpec, resolve_config
    from trainer.train import train

    th.set_num_threads(int(job.get("torch_threads") or 1))
    spec = JobSpec.model_validate(job["spec"])
    config = resolve_config(spec, job["configs_dir"])
    demos = from_store(job["demos_dir"], config.demos) if config.uses_demos else None
    train(
        config,
        out_dir=run_dir,
        demos=demos,
        resume=True,
        progress_bar=False,
        callbacks=[ReportProgress(job["id"], config.max_steps, reports)],
    )

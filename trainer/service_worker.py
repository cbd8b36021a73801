"""One training job in a worker process of the trainer service: `python -m trainer.service_worker`.

The service (`trainer.worker_process.Worker`) starts it as

    python -m trainer.service_worker --parent PID --run-dir DIR --report-fd FD

with the job's JSON on stdin. The worker resolves the job's config, builds its demos from the
service's store, trains into DIR (resuming from the newest checkpoint there, if a crash cut an
earlier attempt short) and writes one JSON report a line to FD:

    {"job": id, "event": "progress", "step", "total", "mean_reward", "success", "eta_s", "fps"}
    {"job": id, "event": "done", "run_dir": ...}
    {"job": id, "event": "failed", "error": "..."}

It cannot outlive the service: before anything heavy is imported it asks Linux for SIGKILL when
its parent dies (`PR_SET_PDEATHSIG`) and then checks that its parent is still PID (a service that
died before that call left it re-parented, and it exits with `EXIT_ORPHANED`); a watchdog thread
repeats the check where there is no prctl. Next it takes an exclusive lock on
`DIR/.worker.lock` and writes its pid there, so a restarted service never has two workers writing
one run and can find (and end) a stray one. Only then come torch and stable-baselines3.

`AVSTUDIO_WORKER_BARRIER=STAGE[,STAGE]:FOLDER` (tests only) makes the worker stop at each STAGE
(`start`: before the prctl; `imports`: after the lock, before the heavy imports), create
`FOLDER/STAGE.<pid>` and wait until `FOLDER/STAGE.go` exists: a test can kill the service at
exactly that moment.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any, Protocol

PR_SET_PDEATHSIG = 1
EXIT_ORPHANED = 75  # the service died before this worker could tie its life to it
BARRIER_ENV = "AVSTUDIO_WORKER_BARRIER"
LOCK_NAME = ".worker.lock"


def die_with_parent(parent: int) -> None:
    """SIGKILL when `parent` dies; exit now if it already has (the prctl comes first, then the
    check, so no moment is left in which the parent can die unnoticed)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    watch_parent(parent)  # for systems without a parent death signal


def watch_parent(parent: int) -> None:
    """Exit (`EXIT_ORPHANED`) as soon as `parent` is no longer this process's parent: now, or
    from a daemon thread that checks twice a second."""
    if os.getppid() != parent:
        os._exit(EXIT_ORPHANED)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(EXIT_ORPHANED)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def barrier(stage: str) -> None:
    """The test hook of the module docstring; does nothing unless BARRIER_ENV names `stage`."""
    wanted, _, folder = os.environ.get(BARRIER_ENV, "").partition(":")
    if stage not in wanted.split(",") or not folder:
        return
    (Path(folder) / f"{stage}.{os.getpid()}").touch()
    while not (Path(folder) / f"{stage}.go").exists():
        time.sleep(0.05)


def lock_run(run_dir: Path) -> IO[str]:
    """Wait for the run folder's lock (a stray worker may still hold it), then record our pid."""
    run_dir.mkdir(parents=True, exist_ok=True)
    lock = open(run_dir / LOCK_NAME, "a+")  # noqa: SIM115 (held until the process ends)
    fcntl.flock(lock, fcntl.LOCK_EX)
    lock.seek(0)
    lock.truncate()
    lock.write(f"{os.getpid()}\n")
    lock.flush()
    return lock


class ReportSink(Protocol):
    """Where a job's progress goes: the report pipe here, a Ray board in `trainer.ray_service`."""

    def put(self, report: dict[str, Any]) -> None: ...


class Reports:
    """JSON lines on the report pipe; the service reads them in its own thread."""

    def __init__(self, fd: int) -> None:
        self._out = os.fdopen(fd, "w", buffering=1, encoding="utf-8")
        self._lock = threading.Lock()

    def put(self, report: dict[str, Any]) -> None:
        with self._lock:
            self._out.write(json.dumps(report) + "\n")


def _finite(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return round(value, 6) if math.isfinite(value) else None


def progress_callback(job_id: str, total: int, reports: ReportSink, every_s: float = 0.5) -> Any:
    """A stable-baselines3 callback that reports step, reward, success and ETA (built here, so
    the module imports stable-baselines3 only after the worker is tied to its service)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ReportProgress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self._last = self._start_time = 0.0
            self._start_step = 0

        def _on_training_start(self) -> None:
            self._start_time = time.monotonic()
            self._start_step = int(self.num_timesteps)

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            now = time.monotonic()
            if now - self._last >= every_s:
                self._last = now
                self.report(now)

        def _on_training_end(self) -> None:
            self.report(time.monotonic())

        def report(self, now: float) -> None:
            step = int(self.num_timesteps)
            fps = (step - self._start_step) / max(now - self._start_time, 1e-9)
            rewards = [e["r"] for e in self.model.ep_info_buffer or []]
            successes = list(getattr(self.model, "ep_success_buffer", None) or [])
            reports.put(
                {
                    "job": job_id,
                    "event": "progress",
                    "step": step,
                    "total": total,
                    "mean_reward": _finite(sum(rewards) / len(rewards)) if rewards else None,
                    "success": _finite(sum(successes) / len(successes)) if successes else None,
                    "fps": _finite(fps),
                    "eta_s": _finite(max(total - step, 0) / fps) if fps > 0 else None,
                }
            )

    return ReportProgress()


def _train(job: dict[str, Any], run_dir: Path, reports: Reports) -> None:
    import torch as th

    from trainer.demos import from_store
    from trainer.jobs import JobSpec, resolve_config
    from trainer.train import train

    th.set_num_threads(int(job.get("torch_threads") or 1))
    spec = JobSpec.model_validate(job["spec"])
    config = resolve_config(spec, job["configs_dir"])
    demos = None
    if config.uses_demos:
        demos = from_store(
            job["demos_dir"], config.demos, strict=spec.strict_demos, method=config.method
        )
    train(
        config,
        out_dir=run_dir,
        demos=demos,
        resume=True,
        progress_bar=False,
        callbacks=[progress_callback(job["id"], config.max_steps, reports)],
    )


def _error_text(exc: BaseException) -> str:
    """A job's error as its operator reads it: our own errors (already in words) as they are,
    anything else (a bug) with its type."""
    from demos_store.errors import StoreError
    from trainer.errors import TrainerError

    if isinstance(exc, TrainerError | StoreError) and str(exc):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trainer.service_worker")
    parser.add_argument("--parent", type=int, required=True, help="pid of the spawning service")
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--report-fd", type=int, required=True)
    args = parser.parse_args(argv)
    barrier("start")
    die_with_parent(args.parent)
    reports = Reports(args.report_fd)
    job: dict[str, Any] = {}
    try:
        job = json.loads(sys.stdin.read())
        lock = lock_run(args.run_dir)
        barrier("imports")
        with lock:
            _train(job, args.run_dir, reports)
    except BaseException as exc:
        error = _error_text(exc)
        reports.put({"job": job.get("id"), "event": "failed", "error": error})
        return 1
    reports.put({"job": job["id"], "event": "done", "run_dir": str(args.run_dir)})
    return 0


if __name__ == "__main__":
    sys.exit(main())

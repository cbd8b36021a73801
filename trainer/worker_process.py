"""The trainer service's side of its worker processes: start, reports, stop, and stray workers.

A `Worker` is one `python -m trainer.service_worker` process (see that module), in its own
process group so that stopping it also ends whatever it started (vector-env subprocesses).
Its reports arrive as JSON lines on a pipe and are collected by a reader thread; the worker
counts as alive until both the process has exited and its last report has been read, so a
`done` written just before the exit is never missed.

`end_stray_workers(jobs_dir)` runs when the service starts: any worker process of a run folder
under `jobs_dir` that is still there (it holds a run's `.worker.lock`, or has not reached it
yet) belongs to a dead service and is killed, so a resumed, cancelled or failed job is never
trained by a leftover. A pid is killed only after `/proc/<pid>/cmdline` shows it is
`trainer.service_worker` for a run folder of ours.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from trainer.service_worker import LOCK_NAME

log = logging.getLogger(__name__)
MODULE = "trainer.service_worker"


class Worker:
    """One worker process and its reports (`drain()`); `stop()` ends its whole process group."""

    def __init__(self, job: dict[str, Any], run_dir: Path) -> None:
        read_fd, write_fd = os.pipe()
        argv = [sys.executable, "-m", MODULE, "--parent", str(os.getpid()),
                "--run-dir", str(run_dir), "--report-fd", str(write_fd)]  # fmt: skip
        try:
            self.process = subprocess.Popen(
                argv, stdin=subprocess.PIPE, pass_fds=(write_fd,), start_new_session=True
            )
        finally:
            os.close(write_fd)
        self.pid = self.process.pid
        self._reports: queue.Queue[dict[str, Any]] = queue.Queue()
        self._reader = threading.Thread(
            target=self._read, args=(read_fd,), daemon=True, name=f"worker-{self.pid}"
        )
        self._reader.start()
        assert self.process.stdin is not None
        with contextlib.suppress(BrokenPipeError):  # a worker that died at once says so below
            self.process.stdin.write(json.dumps(job).encode())
            self.process.stdin.close()

    def _read(self, fd: int) -> None:
        with os.fdopen(fd, "r", encoding="utf-8", errors="replace") as lines:
            for line in lines:
                with contextlib.suppress(ValueError):
                    self._reports.put(json.loads(line))

    def drain(self) -> list[dict[str, Any]]:
        """The reports that arrived since the last call."""
        out = []
        while True:
            try:
                out.append(self._reports.get_nowait())
            except queue.Empty:
                return out

    def is_alive(self) -> bool:
        return self.process.poll() is None or self._reader.is_alive()

    @property
    def exitcode(self) -> int | None:
        return self.process.poll()

    def join(self, timeout: float | None = None) -> None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout)
        self._reader.join(timeout)

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM to the group, SIGKILL after `grace_s`; returns once the process is reaped."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pid, sig)
            try:
                self.process.wait(grace_s)
                break
            except subprocess.TimeoutExpired:
                continue
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)  # whatever it started, if still there
        self.join(grace_s)


def worker_run_dir(pid: int) -> Path | None:
    """The run folder of a `trainer.service_worker` process, or None for any other process."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    args = [a.decode(errors="replace") for a in argv]
    if MODULE not in args or "--run-dir" not in args[:-1]:
        return None
    return Path(args[args.index("--run-dir") + 1])


def _held(lock_path: Path) -> bool:
    try:
        with open(lock_path, "a+") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(lock, fcntl.LOCK_UN)
            return False
    except OSError:
        return False


def _lock_holder(lock_path: Path) -> int | None:
    if not _held(lock_path):
        return None
    with contextlib.suppress(OSError, ValueError):
        return int(lock_path.read_text().split()[0])
    return None


def _gone(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] in ("Z", "X")  # a zombie holds no lock


def end_stray_workers(jobs_dir: Path, timeout_s: float = 30.0) -> list[int]:
    """Kill every worker process of a run folder under `jobs_dir`; returns their pids."""
    jobs_dir = jobs_dir.resolve()
    found: set[int] = set()
    for lock_path in jobs_dir.glob(f"*/run/{LOCK_NAME}"):
        pid = _lock_holder(lock_path)
        if pid is None:
            continue
        run_dir = worker_run_dir(pid)
        if run_dir is not None and run_dir.resolve() == lock_path.parent.resolve():
            found.add(pid)
        else:
            log.warning("%s is held by pid %s, which is not a training worker", lock_path, pid)
    proc = Path("/proc")
    for entry in proc.iterdir() if proc.is_dir() else ():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            run_dir = worker_run_dir(int(entry.name))
            if run_dir is not None and run_dir.resolve().is_relative_to(jobs_dir):
                found.add(int(entry.name))
    for pid in found:
        log.warning("ending stray training worker %s (its service is gone)", pid)
        with contextlib.suppress(ProcessLookupError, PermissionError):
            pgid = os.getpgid(pid)
            os.killpg(pgid, signal.SIGKILL) if pgid == pid else os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + timeout_s
    while not all(_gone(pid) for pid in found) and time.monotonic() < deadline:
        time.sleep(0.05)
    return sorted(found)

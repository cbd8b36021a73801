"""An experiment killed outright (SIGKILL or an unhandled SIGTERM) takes its training workers
with it: they stop instead of training on, unseen, for the rest of their runs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.polling import scaled, wait_for

pytestmark = pytest.mark.process  # real spawned processes

REPO = Path(__file__).resolve().parents[2]
# Two workers, each busy until a signal ends it (as a run would be); the pool spawns a worker
# per task inside `submit`, so both pids are known when the second returns.
DRIVER = """
import signal
from rich.progress import Progress
from trainer.runs import RunPool

pool = RunPool(2, Progress(disable=True))
busy = [pool.pool.submit(signal.pause) for _ in range(2)]
print(*pool.pool._processes, flush=True)
signal.pause()
"""


def _alive(pid: int) -> bool:
    """Running (a zombie nobody reaped yet has stopped: it counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_workers_stop_when_the_experiment_process_is_killed(sig):
    driver = subprocess.Popen(
        [sys.executable, "-c", DRIVER], cwd=REPO, stdout=subprocess.PIPE, text=True,
        env=os.environ | {"PYTHONPATH": str(REPO)},
    )  # fmt: skip
    try:
        line = driver.stdout.readline()  # the workers' pids, once both run
        workers = [int(p) for p in line.split()]
        assert len(workers) == 2 and all(_alive(p) for p in workers), line
        driver.send_signal(sig)
        driver.wait(scaled(30))
        wait_for(lambda: not any(_alive(p) for p in workers), 60, 0.1, "the workers to stop")
    finally:
        driver.kill()
        driver.wait()
        for pid in workers if "workers" in locals() else []:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)

"""Training workers cannot outlive their trainer service (issue 17, item 1).

Real processes throughout: `python -m trainer.service_cli` on real Zenoh, its real worker
processes, SIGKILL. The worker's test barrier (`AVSTUDIO_WORKER_BARRIER`, a file it waits for)
holds it at the exact moment of its start-up the test is about, with no sleeps.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from demos_store.bus import BusConfig, free_endpoint, open_session
from tests.polling import scaled
from tests.polling import wait_for as _wait_for
from tests.trainer.support import REPO, SMALL, Service, workers_of, workers_under
from trainer.service_client import TrainingClient
from trainer.service_worker import BARRIER_ENV, LOCK_NAME
from trainer.worker_process import end_stray_workers

wait_for = functools.partial(_wait_for, timeout=90.0)
LONG = {"method": "rl", "steps": 10**6, "overrides": SMALL}


@pytest.fixture
def studio():
    """(endpoint, training client) of a studio-side peer the service connects to."""
    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=[endpoint]))
    client = TrainingClient(session, timeout_s=scaled(10.0))
    yield endpoint, client
    client.close()
    session.close()


def at_barrier(folder: Path, stage: str) -> int:
    """The pid of the worker waiting at `stage` (polled until one is)."""
    marks = wait_for(lambda: list(folder.glob(f"{stage}.*[0-9]")), what=f"a worker at {stage}")
    return int(marks[0].suffix[1:])


def gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[0] in "ZX"
    except OSError:
        return True


def cancel_and_assert_nothing_left(client: TrainingClient, service: Service, job: str, data: Path):
    """Restarted service: the job resumes in a new worker; cancel ends it, no worker is left."""
    wait_for(lambda: workers_of(service.proc.pid), what="the resumed job's worker")
    assert client.progress(job, refresh=True)["status"] == "running"
    assert client.cancel(job)["status"] == "cancelled"
    assert workers_under(data) == []


@pytest.mark.parametrize("stage", ["imports", "start"])
def test_a_service_killed_while_its_worker_starts_leaves_no_worker(studio, tmp_path, stage):
    """`imports`: the worker has its parent death signal; `start`: the service dies before the
    worker could ask for it, and the worker sees it was re-parented and exits."""
    endpoint, client = studio
    data, barrier = tmp_path / "trainer", tmp_path / "barrier"
    barrier.mkdir()
    stages = "start,imports" if stage == "start" else stage  # an orphan would stop at imports
    service = Service(data, endpoint, tmp_path / "s.log", **{BARRIER_ENV: f"{stages}:{barrier}"})
    job = client.submit(LONG)
    worker = at_barrier(barrier, stage)
    assert workers_of(service.proc.pid) == [worker]
    service.kill()
    if stage == "start":
        wait_for(lambda: _ppid(worker) != service.proc.pid, what="the worker's re-parenting")
        (barrier / "start.go").touch()  # let it go on: it must notice its service is gone
    wait_for(lambda: gone(worker), what=f"worker {worker} to end with its service")
    assert stage == "imports" or not (barrier / f"imports.{worker}").exists()
    assert workers_under(data) == []

    service = Service(data, endpoint, tmp_path / "s.log")
    try:
        assert service.ready["recovered"] == [job] and service.ready["stray_workers"] == []
        cancel_and_assert_nothing_left(client, service, job, data)
    finally:
        service.stop()
    assert workers_under(data) == []


def _ppid(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[-1].split()[1])
    except OSError:
        return -1


def test_a_stray_worker_holding_the_run_lock_is_ended_when_the_service_starts(studio, tmp_path):
    """A worker no live service owns (started by hand, or left by an older service) holds the
    job's run lock: the starting service verifies it by its command line and kills it, and the
    job resumes in the service's own worker."""
    endpoint, client = studio
    data, barrier = tmp_path / "trainer", tmp_path / "barrier"
    barrier.mkdir()
    service = Service(data, endpoint, tmp_path / "s.log", **{BARRIER_ENV: f"imports:{barrier}"})
    job = client.submit(LONG)
    first = at_barrier(barrier, "imports")
    service.kill()
    wait_for(lambda: gone(first), what="the first worker to end with its service")

    run_dir = data / "jobs" / job / "run"
    read_fd, write_fd = os.pipe()
    stray = subprocess.Popen(
        [sys.executable, "-m", "trainer.service_worker", "--parent", str(os.getpid()),
         "--run-dir", str(run_dir), "--report-fd", str(write_fd)],
        stdin=subprocess.PIPE, pass_fds=(write_fd,), cwd=REPO,
        env=dict(os.environ, PYTHONPATH=str(REPO), **{BARRIER_ENV: f"imports:{barrier}"}),
    )  # fmt: skip
    os.close(write_fd)
    stray.stdin.write(json.dumps({"id": job}).encode())
    stray.stdin.close()
    wait_for(lambda: (barrier / f"imports.{stray.pid}").exists(), what="the stray at its lock")
    assert (run_dir / LOCK_NAME).read_text().split() == [str(stray.pid)]

    service = Service(data, endpoint, tmp_path / "s.log")
    try:
        assert service.ready["stray_workers"] == [stray.pid]
        assert stray.wait(scaled(30)) == -9  # SIGKILL, before the job resumed
        cancel_and_assert_nothing_left(client, service, job, data)
    finally:
        service.stop()
        os.close(read_fd)


def test_only_real_workers_of_this_data_folder_are_ended(tmp_path):
    """A process that is not a training worker, holding a run lock with its pid in the file, is
    left alone (the pid is checked against /proc/<pid>/cmdline before anything is killed)."""
    jobs = tmp_path / "trainer" / "jobs"
    lock = jobs / "j1" / "run" / LOCK_NAME
    lock.parent.mkdir(parents=True)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(lock)], stdin=subprocess.PIPE, stdout=subprocess.PIPE
    )
    assert holder.stdout.readline() == b"locked\n"
    assert lock.read_text().split() == [str(holder.pid)]
    try:
        assert end_stray_workers(jobs) == []
        assert holder.poll() is None
    finally:
        holder.communicate(b"")


HOLD = """
import fcntl, os, sys
f = open(sys.argv[1], "a+")
fcntl.flock(f, fcntl.LOCK_EX)
f.write(f"{os.getpid()}\\n"); f.flush()
print("locked", flush=True)
sys.stdin.read()
"""

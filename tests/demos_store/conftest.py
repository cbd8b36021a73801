"""Shared fixtures: real stores in tmp dirs, real Zenoh sessions on free loopback ports."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from demos_store import DemoStore, Episode
from demos_store.bus import BusConfig, free_endpoint, open_session
from demos_store.synthetic import synthetic_episode
from tests.polling import scaled, wait_for

REPO = Path(__file__).resolve().parents[2]
WORKERS = Path(__file__).with_name("workers.py")


@pytest.fixture
def store(tmp_path: Path) -> Iterator[DemoStore]:
    with DemoStore(tmp_path / "data") as s:
        yield s


@pytest.fixture
def episode() -> Episode:
    return synthetic_episode(40, seed=1)


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@pytest.fixture
def session_pair(endpoint: str) -> Iterator[tuple]:
    """(listening session, connected session), both loopback peers without multicast."""
    a = open_session(BusConfig(listen=[endpoint]))
    b = open_session(BusConfig(connect=[endpoint]))
    yield a, b
    b.close()
    a.close()


class Worker:
    """A real OS process running ``workers.py``; line-oriented JSON over stdin/stdout."""

    def __init__(self, *args: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(
            [sys.executable, str(WORKERS), *args],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
        )

    def send(self, message: dict) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps(message) + "\n")
        self.proc.stdin.flush()

    def read(self) -> dict:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker exited with {self.proc.wait()}")
        return json.loads(line)

    def ask(self, message: dict) -> dict:
        self.send(message)
        return self.read()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()

    def stop(self) -> int:
        if self.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.send({"cmd": "quit"})
            try:
                return self.proc.wait(scaled(10))
            except subprocess.TimeoutExpired:
                self.kill()
        return self.proc.returncode


@pytest.fixture
def workers() -> Iterator[Callable[..., Worker]]:
    started: list[Worker] = []

    def start(*args: str) -> Worker:
        worker = Worker(*args)
        started.append(worker)
        return worker

    yield start
    for worker in started:
        worker.stop()


def wait_routed(session, key: str, timeout: float = 10.0) -> bool:
    """Wait until a subscriber for ``key`` is known to ``session`` (puts will not be dropped)."""
    probe = session.declare_publisher(key)
    try:
        return wait_for(lambda: bool(getattr(probe.matching_status, "matching", False)), timeout)
    finally:
        probe.undeclare()

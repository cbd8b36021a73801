"""A store write the disk refuses keeps the recording (issue 17, items 2 and 3).

Real failures, no mocks: the studio's data directory lives on a small tmpfs of its own that the
test fills up (ENOSPC, SQLite's "database or disk is full"), and a file put where the store
expects its `episodes/` folder (ENOTDIR; runs without root too). A read-only remount is refused
(EBUSY) while SQLite holds the store open, and root ignores file modes, so those two are not
how the 503 is produced here. `stop` and `accept` answer 507/503 with one line, the steps stay
in memory, the session stays consistent, and the same command stores them once the disk is
back.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.web.app import create_app
from tests.server.conftest import make_studio


def _mount(*args: str) -> bool:
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@pytest.fixture
def disk(tmp_path: Path) -> Iterator[Path]:
    """A 64 MiB tmpfs of the test's own (skipped where mounting is not allowed)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if not _mount("-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mnt)):
        pytest.skip("mounting a tmpfs needs root (test_a_broken_episodes_folder runs anywhere)")
    yield mnt
    _mount("-o", "remount,rw", str(mnt))
    subprocess.run(["umount", "-l", str(mnt)], check=False)


@contextlib.contextmanager
def full(mnt: Path) -> Iterator[None]:
    """Fill the filesystem to the last byte, then give the space back."""
    filler = mnt / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        for chunk in (1 << 20, 4096, 1):
            with contextlib.suppress(OSError):
                while os.write(fd, b"\0" * chunk):
                    pass
        with pytest.raises(OSError) as exc:
            os.write(fd, b"\0")
        assert exc.value.errno == errno.ENOSPC
    finally:
        os.close(fd)
    try:
        yield
    finally:
        filler.unlink()


class Api:
    """The studio over its real ASGI app, one recording session."""

    def __init__(self, client: TestClient, token: str) -> None:
        self.client, self.auth = client, {"Authorization": f"Bearer {token}"}
        body = {"mode": "vr", "operator": "ann", "seed": 3}
        self.sid = client.post("/api/sessions", json=body, headers=self.auth).json()["id"]

    def post(self, path: str, body: dict):
        return self.client.post(f"/api/sessions/{self.sid}/{path}", json=body, headers=self.auth)

    def record(self, steps: int) -> None:
        assert self.post("recording", {"action": "start"}).status_code == 200
        for _ in range(steps):
            assert self.post("teleop", {"key": "O"}).status_code == 200

    def state(self) -> dict:
        return self.client.get(f"/api/sessions/{self.sid}", headers=self.auth).json()["state"]


def refused(response, status: int, *words: str) -> str:
    assert response.status_code == status, response.text
    detail = response.json()["detail"]
    assert "\n" not in detail and all(w in detail for w in words), detail
    return detail


@pytest.fixture
def api(disk: Path) -> Iterator[tuple[Api, Path]]:
    studio = make_studio(disk / "data")
    with TestClient(create_app(studio)) as client:
        yield Api(client, studio.token), disk
    studio.close()


def test_stop_on_a_full_disk_is_507_keeps_the_steps_and_a_retry_stores_them(api):
    api, disk = api
    api.record(3)
    with full(disk):
        refused(api.post("recording", {"action": "stop"}), 507, "disk is full", "3 recorded steps")
        state = api.state()
        assert state["recording"] == "recording" and state["recorded_steps"] == 3
        r = api.post("recording", {"action": "start"})  # the session did not lose track
        refused(r, 409, "already recording")
        refused(api.post("recording", {"action": "stop"}), 507, "disk is full")  # still full
    r = api.post("recording", {"action": "stop"})
    assert r.status_code == 200, r.text
    state = r.json()["state"]
    assert state["recording"] == "review" and state["recorded_steps"] == 3
    demo = api.client.get(f"/api/demos/{state['last_episode_id']}").json()
    assert demo["n_steps"] == 3 and demo["status"] == "pending"
    assert len(api.client.get("/api/demos").json()) == 1  # stored once


def test_accept_on_a_full_disk_is_507_keeps_the_review_and_a_retry_accepts(api):
    api, disk = api
    api.record(2)
    episode_id = api.post("recording", {"action": "stop"}).json()["state"]["last_episode_id"]
    with sqlite3.connect(disk / "data" / "store.sqlite") as db:  # SQLite's log has no room left
        assert db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0] == 0
    with full(disk):
        r = api.post("recording", {"action": "accept"})
        refused(r, 507, f"could not accept {episode_id}", "disk is full", "kept in review")
        assert api.state()["recording"] == "review"
        r = api.client.post(f"/api/demos/{episode_id}/accept", json={}, headers=api.auth)
        refused(r, 507, "disk is full")  # the REST review path: no 500 either
        assert api.client.get(f"/api/demos/{episode_id}").json()["status"] == "pending"
    assert api.post("recording", {"action": "accept"}).json()["state"]["recording"] == "idle"
    assert api.client.get(f"/api/demos/{episode_id}").json()["status"] == "accepted"


def test_a_broken_episodes_folder_is_503_and_the_retry_stores_the_steps(tmp_path):
    """Runs without root: a file where the store expects its `episodes/` folder (ENOTDIR)."""
    studio = make_studio(tmp_path / "data")
    try:
        with TestClient(create_app(studio)) as client:
            api = Api(client, studio.token)
            api.record(2)
            episodes = studio.store.episodes_dir
            episodes.rename(episodes.with_name("episodes.away"))
            episodes.write_text("not a folder")
            refused(
                api.post("recording", {"action": "stop"}),
                503,
                "Not a directory",
                "2 recorded steps",
            )
            assert api.state()["recorded_steps"] == 2
            episodes.unlink()
            episodes.with_name("episodes.away").rename(episodes)
            state = api.post("recording", {"action": "stop"}).json()["state"]
            assert state["recording"] == "review"
            assert client.get(f"/api/demos/{state['last_episode_id']}").json()["n_steps"] == 2
    finally:
        studio.close()

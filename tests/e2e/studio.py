"""A real studio for browser tests: `avstudio serve` as a child process on free loopback ports.

The process gets its own data directory and a known token, and is stopped at the end. Tests talk
to it through :class:`Studio` (REST with the token) and read its store directly to check that
what the pages did reached the disk.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from demos_store import DemoStore
from tests.polling import scaled, wait_for

REPO = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 120.0  # scaled by wait_for (AVSTUDIO_TEST_TIMEOUT_SCALE)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Studio:
    """A running `avstudio serve`: its URLs, token and data directory."""

    base_url: str
    token: str
    data_dir: Path
    log_path: Path
    process: subprocess.Popen
    viser_port: int = 0  # viser's internal port (127.0.0.1 only; browsers use /viser/)
    link: str = ""  # the studio link with #token=... it printed (only when it made the token)
    client: httpx.Client = field(init=False)

    def __post_init__(self) -> None:
        self.client = httpx.Client(
            base_url=self.base_url,
            headers={"Authorization": f"Bearer {self.token}"} if self.token else {},
            timeout=scaled(30.0),
        )

    def call(self, method: str, path: str, json: Any = None, expect: int | None = None) -> Any:
        """One REST call; a status other than ``expect`` (default: any 2xx) fails with the body."""
        res = self.client.request(method, path, json=json)
        ok = res.status_code == expect if expect is not None else res.is_success
        if not ok:
            raise AssertionError(f"{method} {path} -> {res.status_code}: {res.text}")
        return res.json() if res.content and "json" in res.headers.get("content-type", "") else None

    def get(self, path: str) -> Any:
        return self.call("GET", path)

    def post(self, path: str, json: Any = None) -> Any:
        return self.call("POST", path, json={} if json is None else json)

    def session(self, session_id: str) -> dict[str, Any]:
        return self.get(f"/api/sessions/{session_id}")

    @property
    def api_port(self) -> int:
        return int(self.base_url.rsplit(":", 1)[1])

    def viser_cookie(self) -> dict[str, str]:
        """The viser cookie `POST /api/login` gives a browser, as a name → value dict."""
        res = self.client.post("/api/login")
        assert res.status_code == 204, res.text
        return dict(res.cookies)

    def viser_headers(self, origin: str | None = None) -> dict[str, str]:
        """What a browser tab of this studio sends on viser's WebSocket: its cookie and Origin."""
        cookie = "; ".join(f"{k}={v}" for k, v in self.viser_cookie().items())
        return {"Cookie": cookie, "Origin": origin or self.base_url}

    def wait_for(self, what: str, fn, timeout: float = 20.0, every: float = 0.1) -> Any:
        """Poll ``fn()`` until it returns something truthy; fail with ``what`` on timeout."""
        return wait_for(fn, timeout, every, what)

    @contextlib.contextmanager
    def store(self) -> Iterator[DemoStore]:
        """The studio's own store, opened beside the server (the store allows several processes)."""
        found = sorted(self.data_dir.rglob("store.sqlite"))
        if not found:
            raise AssertionError(f"no store.sqlite under {self.data_dir}")
        with DemoStore(found[0].parent, create=False, verify="none") as s:
            yield s

    def log_tail(self, n: int = 60) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return "(no log)"


def start_studio(
    tmp: Path, token: str | None = "e2e-token", host: str = "127.0.0.1", extra: tuple[str, ...] = ()
) -> Studio:
    """Start `avstudio serve` and wait until `GET /api/health` answers (on 127.0.0.1).

    ``token=None`` starts it as `make run` does on a fresh data directory: the studio makes
    its own token and prints it once in the studio link, which ``studio.link`` then holds.
    """
    api_port, viser_port = free_port(), free_port()
    data_dir = tmp / "data"
    log_path = tmp / "serve.log"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("AVSTUDIO_TOKEN", None)
    if token is not None:
        env["AVSTUDIO_TOKEN"] = token
    env.setdefault("OMP_NUM_THREADS", "1")
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "serve",
        "--host",
        host,
        "--api-port",
        str(api_port),
        "--viser-port",
        str(viser_port),
        "--data-dir",
        str(data_dir),
        *(["--token", token] if token is not None else []),
        "--zenoh-listen",
        f"tcp/127.0.0.1:{free_port()}",
        *extra,  # more `avstudio serve` options
    ]
    log = log_path.open("wb")
    process = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )
    studio = Studio(
        f"http://127.0.0.1:{api_port}", token or "", data_dir, log_path, process, viser_port
    )

    def healthy() -> bool:
        if process.poll() is not None:
            raise RuntimeError(
                f"avstudio serve exited with {process.returncode}:\n{studio.log_tail()}"
            )
        try:
            return studio.client.get("/api/health", timeout=scaled(2.0)).status_code == 200
        except httpx.TransportError:
            return False

    try:
        wait_for(healthy, START_TIMEOUT_S, 0.25, "avstudio serve to answer /api/health")
    except AssertionError as late:
        stop_studio(studio)
        raise RuntimeError(f"{late}:\n{studio.log_tail()}") from None
    if token is None:
        studio.link = wait_for(lambda: _printed_link(studio), 30, 0.1, "the studio link")
        studio.token = studio.link.split("#token=", 1)[1]
        studio.client.headers["Authorization"] = f"Bearer {studio.token}"
    return studio


def _printed_link(studio: Studio) -> str | None:
    """The `studio (web UI): URL#token=...` line of the start banner, once it is printed."""
    for line in studio.log_path.read_text(errors="replace").splitlines():
        if "studio (web UI):" in line and "#token=" in line:
            return line.split("studio (web UI):", 1)[1].strip()
    return None


def stop_studio(studio: Studio) -> None:
    studio.client.close()
    if studio.process.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(studio.process.pid, signal.SIGINT)
        try:
            studio.process.wait(timeout=scaled(15))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(studio.process.pid, signal.SIGKILL)
            studio.process.wait(timeout=scaled(5))

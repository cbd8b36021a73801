"""The closed loop's real processes for tests: `avstudio serve` and `avstudio trainer-service`.

    endpoint = free_endpoint()
    with StudioProcess(tmp / "studio", endpoint) as studio, \\
         TrainerProcess(tmp / "trainer", endpoint) as trainer:
        studio.post("/api/train", json={...})

The studio listens (Zenoh peer on a free loopback port, admitting only its credentials' users),
the trainer service connects to it as a client with the studio's ``credentials/trainer.json``:
the same shape as docker-compose.yml with the studio standing in for the router.
Both write their logs into their data folder's parent; `log_tail()` shows the end on failure.
Also: `untrained_policy` puts an (untrained, real) BinPicking policy into a `PolicyRegistry`
without training, for preview tests.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx

from tests.polling import scaled, wait_for

REPO = Path(__file__).resolve().parents[1]
TOKEN = "closed-loop-token"
START_TIMEOUT_S = 60.0  # scaled by wait_for (AVSTUDIO_TEST_TIMEOUT_SCALE)
ENV = {"pool_size": 2}  # two cached fills: envs start fast in both processes
SMALL_JOB = {  # a few seconds of PPO on the twin: 2 envs, 256-step rollouts
    "env.n_envs": 2,
    "env.kwargs": ENV,
    "hyperparameters.n_steps": 256,
    "hyperparameters.batch_size": 128,
    "checkpoint_interval": 1024,
    "behavioral_cloning.batch_size": 128,
    "behavioral_cloning.samples_per_update": 256,
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVSTUDIO_")}
    return env | {"PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}


class _Process:
    log_path: Path
    process: subprocess.Popen

    def log_tail(self, n: int = 60) -> str:
        with contextlib.suppress(OSError):
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        return "(no log)"

    def stop(self, timeout: float = 20.0) -> None:
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout=scaled(timeout))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=scaled(5))

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class StudioProcess(_Process):
    """`avstudio serve` (API, viser, Zenoh peer listening on `endpoint`) in its own process."""

    def __init__(self, data_dir: Path, endpoint: str, viser: bool = True) -> None:
        self.data_dir, self.endpoint = Path(data_dir), endpoint
        self.api_port, self.viser_port = free_port(), free_port()
        self.url = f"http://127.0.0.1:{self.api_port}"
        self.log_path = self.data_dir.parent / f"{self.data_dir.name}.log"
        self.data_dir.parent.mkdir(parents=True, exist_ok=True)
        cmd = [
            sys.executable, "-m", "server.cli", "serve", "--api-port", str(self.api_port),
            "--viser-port", str(self.viser_port), "--data-dir", str(self.data_dir),
            "--token", TOKEN, "--zenoh-listen", endpoint, "--no-defaults",
        ]  # fmt: skip
        with self.log_path.open("wb") as log:
            self.process = subprocess.Popen(
                cmd, cwd=REPO, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        self.client = httpx.Client(
            base_url=self.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=scaled(30.0)
        )

        def healthy() -> bool:
            if self.process.poll() is not None:
                raise RuntimeError(f"avstudio serve exited:\n{self.log_tail()}")
            with contextlib.suppress(httpx.TransportError):
                return self.client.get("/api/health", timeout=scaled(2.0)).status_code == 200
            return False

        try:
            wait_for(healthy, START_TIMEOUT_S, 0.2, "avstudio serve to answer /api/health")
        except AssertionError as late:
            self.stop()
            raise RuntimeError(f"{late}:\n{self.log_tail()}") from None

    def get(self, path: str, **kw) -> Any:
        r = self.client.get(path, **kw)
        assert r.status_code == 200, (path, r.status_code, r.text)
        return r.json()

    def post(self, path: str, expect: int | None = None, **kw) -> Any:
        r = self.client.post(path, **kw)
        if expect is not None:
            assert r.status_code == expect, (path, r.status_code, r.text, self.log_tail(20))
        return r

    def record_demo(self, actions: list[list[float]], operator: str = "loop") -> str:
        """A VR session, a recording of `actions` through the teleop API, accepted: its id."""
        session = self.post(
            "/api/sessions", 201, json={"mode": "vr", "operator": operator, "input_device": "api"}
        ).json()
        sid = session["id"]
        self.post(f"/api/sessions/{sid}/recording", 200, json={"action": "start"})
        for action in actions:
            self.post(f"/api/sessions/{sid}/teleop", 200, json={"action": action})
        state = self.get(f"/api/sessions/{sid}")["state"]
        if state["recording"] == "recording":
            self.post(f"/api/sessions/{sid}/recording", 200, json={"action": "stop"})
        episode_id = self.get(f"/api/sessions/{sid}")["state"]["last_episode_id"]
        self.post(f"/api/sessions/{sid}/recording", 200, json={"action": "accept"})
        self.client.delete(f"/api/sessions/{sid}")
        return episode_id

    @property
    def credentials(self) -> Path:
        """The studio's bus credentials folder (made on its first start)."""
        return self.data_dir / "credentials"

    def stop(self, timeout: float = 20.0) -> None:
        self.client.close()
        super().stop(timeout)


class TrainerProcess(_Process):
    """`avstudio trainer-service` connected (client mode) to `endpoint` with `credentials` (a
    studio's trainer.json; None: none); `ready` is its line."""

    def __init__(self, data_dir: Path, endpoint: str, credentials: Path | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.log_path = self.data_dir.parent / f"{self.data_dir.name}.log"
        self.data_dir.parent.mkdir(parents=True, exist_ok=True)
        cmd = [
            sys.executable, "-m", "server.cli", "trainer-service", "--data-dir",
            str(self.data_dir), "--zenoh-connect", endpoint, "--resync-s", "0.5",
            "--log-level", "WARNING",
        ]  # fmt: skip
        if credentials is not None:
            cmd += ["--credentials", str(credentials)]
        with self.log_path.open("wb") as log:
            self.process = subprocess.Popen(
                cmd, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=log, text=True,
                start_new_session=True,
            )  # fmt: skip
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"trainer service exited: {self.log_tail()}")
        self.ready = json.loads(line)

    def demo_ids(self) -> set[str]:
        """Episode ids in the service's own store (read-only look at its SQLite)."""
        import sqlite3

        path = self.data_dir / "demos" / "store.sqlite"
        if not path.exists():
            return set()
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
            return {row[0] for row in db.execute("SELECT id FROM episodes")}


def untrained_policy(registry, tmp: Path, seed: int = 0):
    """A real (untrained) PPO policy for the BinPicking twin, added to `registry`."""
    import yaml

    from trainer.config import load_config
    from trainer.train import build_model, build_vec_env

    config = load_config(REPO / "configs" / "rl.yaml", seed=seed).with_overrides(
        **{"env.n_envs": 1, "env.kwargs": ENV}
    )
    venv = build_vec_env(config.env.id, 1, seed, config.env.vec_env, config.env.kwargs)
    try:
        model = build_model(config, venv)
    finally:
        venv.close()
    return registry.add_model(
        model,
        yaml.safe_dump(config.model_dump(mode="json")),
        {"num_timesteps": 0, "curve": []},
        {"source": {"test": "untrained"}},
    )

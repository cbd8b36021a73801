"""`avstudio experiment --backend ray` on a real two-node Ray cluster on loopback (issue 19).

The head and a worker node are `ray start --block` processes, 1 CPU each, with their own temp
dirs and token; each in its own session, so the finalizer kills exactly them (never
`ray stop`, which would end every Ray node of this user on the machine). The experiment (2
methods × 2 seeds × 4,096 steps on the fast reach env) runs through the CLI; once a run on the
worker node has logged its first rollout, the worker node's raylet is killed. The experiment
still finishes with every run, the report notes the retry, and the report equals the local
backend's for the same seeds once the lines that differ by nature (date, wall times, command,
the retry note) are masked. No mid-run checkpoint reaches the driver here (the interval is
beyond the run), so the retry starts over and stays deterministic; resuming from a shipped
checkpoint is tested without a cluster in tests/trainer/test_checkpoint_data.py, and through
a dead driver here: the driver is SIGKILLed once a run's checkpoint reached `--storage`, the
same command is run again, and the interrupted run resumes from that checkpoint (it runs
first, while the worker node is still up).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import signal
import socket
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from tests.polling import scaled, wait_for
from tests.trainer.support import REACH_ENV, small_config
from trainer.config import dump_config
from trainer.run_storage import RunStorage

# real processes and training, not the unit tier (tests/conftest.py: make test, not test-fast)
pytestmark = [pytest.mark.process, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")
STEPS = 4096
ARGS = [
    *("--methods", "rl,rl_wide", "--seeds", "2", "--steps", str(STEPS), "--workers", "2"),
    *("--eval-episodes", "5", "--no-references", "--json", "--no-progress"),
]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1",
            "RAY_USAGE_STATS_ENABLED": "0"}  # fmt: skip


class Node:
    """One `ray start --block` process in a session of its own."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = open(log, "w")  # noqa: SIM115 (closed in kill)
        self.tmp = log.with_suffix(".tmp")
        self.tmp.mkdir()
        env = env | {"TMPDIR": str(self.tmp), "RAY_worker_niceness": "0"}  # see connect()
        self.proc = subprocess.Popen(
            [str(RAY), "start", "--block", "--node-ip-address=127.0.0.1", "--num-cpus=1",
             "--disable-usage-stats", *args],
            stdout=self.log, stderr=subprocess.STDOUT, env=env, cwd=REPO, start_new_session=True,
        )  # fmt: skip

    def processes(self) -> list[psutil.Process]:
        try:
            return psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def raylet(self) -> psutil.Process | None:
        return next((p for p in self.processes() if p.name() == "raylet"), None)

    def runs(self) -> set[Path]:
        """The runs on this node that have logged their first rollout (their temporary run
        folders are under this node's TMPDIR; a killed task leaves its folder behind)."""
        return set(self.tmp.glob("avstudio-run-*/run/metrics.json"))

    def kill(self) -> None:
        """SIGKILL the node's whole session (its raylet, GCS, workers), then reap it."""
        members = [self.proc.pid, *(p.pid for p in self.processes())]
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        for pid in members:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        self.proc.wait(timeout=scaled(30))
        self.log.close()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head and a worker node on loopback; yields (address, env, worker node)."""
    root = tmp_path_factory.mktemp("ray")
    env = _env() | {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    port = _free_port()
    nodes = []
    try:
        head = Node(
            ["--head", f"--port={port}", "--include-dashboard=false",
             f"--ray-client-server-port={_free_port()}", f"--dashboard-port={_free_port()}",
             f"--temp-dir={root / 'head'}"],
            env, root / "head.log",
        )  # fmt: skip
        nodes.append(head)

        def listening() -> bool:
            with socket.socket() as sock:
                return sock.connect_ex(("127.0.0.1", port)) == 0

        wait_for(listening, timeout=120, what="the head's GCS port")
        worker = Node(
            [f"--address=127.0.0.1:{port}", f"--temp-dir={root / 'worker'}"],
            env, root / "worker.log",
        )  # fmt: skip
        nodes.append(worker)
        wait_for(worker.raylet, timeout=120, what="the worker node's raylet")
        yield f"127.0.0.1:{port}", env, worker
    finally:
        for node in reversed(nodes):
            node.kill()


def _configs(root: Path) -> Path:
    folder = root / "configs"
    folder.mkdir()
    common = {"env.id": REACH_ENV, "checkpoint_interval": 100_000}
    dump_config(small_config("rl", STEPS, **common), folder / "rl.yaml")
    wide = small_config("rl", STEPS, **common, **{"network_settings.hidden_units": 32})
    dump_config(wide.with_overrides(method="rl_wide"), folder / "rl_wide.yaml")
    return folder


def _experiment(
    out: Path, configs: Path, env: dict[str, str], *extra: str, args: list[str] = ARGS
) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "server.cli", "experiment", "--config-dir", str(configs),
         "--out", str(out), *args, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env,
        start_new_session=True,  # its own process group: a kill ends the driver, no one else
    )  # fmt: skip


def _interrupted(storage: Path, steps: int) -> str | None:
    """A run whose whole checkpoint (its manifest landed) reached storage before its first
    half, with no result yet."""
    for manifest in storage.glob("*/seed-*/ray-checkpoint/manifest.json"):
        run = manifest.parents[1]
        rel = f"{run.parent.name}/{run.name}"
        files = RunStorage(storage).read_set(f"{rel}/ray-checkpoint")
        if files is None:  # being replaced as we read it
            continue
        early = json.loads(files["checkpoint.json"])["num_timesteps"] < steps // 2
        if early and not (run / "result.json").exists():
            return rel
    return None


def test_a_killed_driver_resumes_from_storage_when_run_again(cluster, tmp_path):
    """SIGKILL the driver once a run's checkpoint is in storage; the same command again
    reuses what finished and resumes the interrupted run from that checkpoint."""
    address, env, _ = cluster
    steps = 8 * STEPS
    folder = tmp_path / "configs"
    folder.mkdir()
    config = small_config("rl", steps, **{"env.id": REACH_ENV, "checkpoint_interval": 1024})
    dump_config(config, folder / "rl.yaml")
    storage = tmp_path / "storage"
    args = [*("--methods", "rl", "--seeds", "2", "--steps", str(steps), "--workers", "2"),
            *("--eval-episodes", "2", "--no-references", "--json", "--no-progress"),
            *("--backend", "ray", "--ray-address", address, "--storage", str(storage))]  # fmt: skip
    first = _experiment(tmp_path / "out", folder, env, args=args)
    try:
        wait_for(lambda: _interrupted(storage, steps), timeout=300, every=0.05,
                 what="a run's checkpoint in storage")  # fmt: skip
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(first.pid, signal.SIGKILL)
        first.communicate(timeout=scaled(60))
    assert first.returncode == -signal.SIGKILL
    # read after the kill: the dead driver may have landed a run between the check and the kill
    run = _interrupted(storage, 2 * steps + 2)  # any checkpoint, no result
    assert run is not None, "every run finished before the driver was killed"
    again = _experiment(tmp_path / "out", folder, env, args=args)
    stdout, stderr = again.communicate(timeout=scaled(600))
    assert again.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout.strip().splitlines()[-1])
    runs = {f"rl/seed-{r['seed']}": r for r in summary["runs"]["rl"]}
    assert sorted(runs) == ["rl/seed-0", "rl/seed-1"]
    assert all(r["num_timesteps"] == steps for r in runs.values())
    assert runs[run]["resumed_from"] > 0, runs[run]  # from the checkpoint, not from scratch
    assert (storage / run / "result.json").is_file() and (storage / run / "test.json").is_file()


def _masked(report: str) -> list[str]:
    """The report without what differs by nature between two runs of the same experiment."""
    lines = []
    for line in report.splitlines():
        if line.startswith("Run 20") or line.startswith("avstudio experiment"):
            continue
        if "retried on Ray" in line or line == "- none":  # the notes: the retry or none
            continue
        lines.append(re.sub(r"\| [\d,.—]+ s \| [\d,.—]+ \|$", "| t | fps |", line))
    return lines


def test_a_killed_worker_node_costs_a_retry_not_the_experiment(cluster, tmp_path):
    address, env, worker = cluster
    configs = _configs(tmp_path)
    earlier = worker.runs()  # an earlier test's runs
    ray_run = _experiment(tmp_path / "ray", configs, env, "--backend", "ray",
                          "--ray-address", address)  # fmt: skip
    try:
        wait_for(lambda: worker.runs() - earlier, timeout=300, every=0.05,
                 what="a run on the worker node")  # fmt: skip
        worker.raylet().kill()
        stdout, stderr = ray_run.communicate(timeout=scaled(600))
    finally:
        if ray_run.poll() is None:
            ray_run.kill()
    assert ray_run.returncode == 0, stderr[-3000:]
    summary = json.loads(stdout.strip().splitlines()[-1])  # Ray may log a line before it
    runs = {(m, r["seed"]) for m, rs in summary["runs"].items() for r in rs}
    assert runs == {(m, s) for m in ("rl", "rl_wide") for s in (0, 1)}
    assert all(r["num_timesteps"] == STEPS for rs in summary["runs"].values() for r in rs)
    retried = [r for rs in summary["runs"].values() for r in rs if r["attempts"] > 1]
    assert retried, "the killed node's run was not retried"
    assert any("retried on Ray" in n and "started over" in n for n in summary["notes"])
    for run in (r for rs in summary["runs"].values() for r in rs):
        run_dir = tmp_path / "ray" / run["run_dir"]
        assert (run_dir / "policy.safetensors").is_file() and (run_dir / "test.json").is_file()
        assert not (run_dir / "policy.zip").exists()  # SB3 zips stay on the node that wrote them

    local = _experiment(tmp_path / "local", configs, _env())
    stdout, stderr = local.communicate(timeout=scaled(600))
    assert local.returncode == 0, stderr[-3000:]
    ray_report = (tmp_path / "ray" / "report.md").read_text()
    local_report = (tmp_path / "local" / "report.md").read_text()
    assert "retried on Ray" in ray_report
    assert _masked(ray_report) == _masked(local_report)


def test_the_local_backend_never_imports_ray(tmp_path):
    """A local experiment in a fresh interpreter leaves `ray` out of `sys.modules`."""
    configs = tmp_path / "configs"
    configs.mkdir()
    dump_config(small_config("rl", 512, **{"env.id": REACH_ENV}), configs / "rl.yaml")
    probe = (
        "import sys; from pathlib import Path; "
        "from trainer.experiment import ExperimentOptions, run_experiment; "
        f"run_experiment(ExperimentOptions(out=Path({str(tmp_path / 'out')!r}), methods=('rl',), "
        f"seeds=1, steps=512, config_dir=Path({str(configs)!r}), eval_episodes=2, "
        "references=False, progress=False)); "
        "print(sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO, env=_env(),
        timeout=scaled(300),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"

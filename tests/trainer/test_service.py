"""The trainer service as its own OS process, on real Zenoh over loopback.

The test process plays the studio: it listens (peer), publishes demos from its own store and
talks to the service through `TrainingClient`. The service runs `python -m trainer.service_cli`
(what `avstudio trainer-service` runs) in client mode, and is killed with SIGKILL mid-job.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from demos_store import DemoStore
from demos_store import credentials as bus_credentials
from demos_store.bus import BusConfig, free_endpoint, open_session
from demos_store.stream import EpisodePublisher
from demos_store.synthetic import synthetic_episode
from tests.polling import scaled
from tests.polling import wait_for as _wait_for
from tests.trainer.support import SMALL, Service, workers_of
from trainer.policies import PolicyRegistry
from trainer.service_client import (
    JobEndedError,
    JobNotFoundError,
    JobRejectedError,
    TrainerUnavailableError,
    TrainingClient,
)
from trainer.signing import load_public_key
from trainer.worker_process import worker_run_dir

REPO = Path(__file__).resolve().parents[2]
wait_for = functools.partial(_wait_for, timeout=60.0)  # a training job takes its time


@pytest.fixture
def creds(tmp_path) -> Path:
    """A studio's bus credentials folder (logins, dictionary, the trainer's signing key)."""
    folder = tmp_path / "studio-data" / "credentials"
    bus_credentials.make(folder)
    return folder


@pytest.fixture
def studio(tmp_path, creds):
    """(session, demo publisher with its store, training client): the studio's side, a peer
    that admits only the users of its credentials."""
    endpoint = free_endpoint()
    dictionary = str(bus_credentials.dictionary_path(creds))
    session = open_session(BusConfig(listen=[endpoint], dictionary_file=dictionary))
    store = DemoStore(tmp_path / "studio", durable=False)
    publisher = EpisodePublisher(session, store)
    client = TrainingClient(session, timeout_s=scaled(5.0))
    yield endpoint, session, publisher, client
    client.close()
    publisher.close()
    store.close()
    session.close()


@pytest.fixture
def signing(creds):
    """(env naming the service's trainer.json, the trainer's public key for the studio)."""
    env = {"AVSTUDIO_CREDENTIALS": str(creds / "trainer.json")}
    return env, load_public_key(creds / "policy-signing.pub")


def publish_demos(publisher: EpisodePublisher, seeds: range) -> list[str]:
    eps = [synthetic_episode(20, obs_dim=9, act_dim=3, seed=s, id=f"d{s}") for s in seeds]
    return [publisher.publish(e).rsplit("/", 1)[-1] for e in eps]


def test_a_job_trains_in_the_service_and_its_policy_reaches_a_late_studio(
    studio, signing, creds, tmp_path
):
    endpoint, session, _, client = studio
    env, public = signing
    with pytest.raises(TrainerUnavailableError):
        TrainingClient(session, timeout_s=0.5).submit({"method": "rl"})
    service = Service(tmp_path / "trainer", endpoint, tmp_path / "service.log", **env)
    try:
        with pytest.raises(JobRejectedError, match="unknown method 'sac9'"):
            client.submit({"method": "sac9"})
        with pytest.raises(JobRejectedError, match=r"hyperparameters\.batch_size"):
            client.submit({"method": "rl", "overrides": {"hyperparameters.batch_size": 10**6}})
        statuses: list[dict] = []
        client.on_status(statuses.append)
        received: list[tuple[bytes, dict]] = []
        client.on_policy(lambda bundle, meta: received.append((bundle, meta)))

        job_id = client.submit({"method": "rl", "steps": 1024, "seed": 1, "overrides": SMALL})
        # a plain put of the studio's job record (server/core/jobs.py's fields) is taken as well
        session.put(
            "avstudio/train/jobs/abc123",
            json.dumps({"job_id": "abc123", "status": "queued", "method": "nope", "steps": 5,
                        "seed": None, "created_at": 1.0, "progress": {}}),
        )  # fmt: skip
        refused = wait_for(lambda: client.progress("abc123"))
        assert refused["status"] == "failed" and "unknown method 'nope'" in refused["error"]
        done = wait_for(lambda: (s := client.progress(job_id)) and s["status"] == "done" and s)
        mine = [s for s in statuses if s["job_id"] == job_id]
        assert mine[0]["status"] in ("queued", "running")
        running = [s for s in mine if s["status"] == "running" and s["step"]]
        assert running and all(s["total"] == 1024 and s["eta_s"] is not None for s in running)
        assert done["step"] == 1024 and done["policy_version"].startswith("v0001-rl-")
        with pytest.raises(JobEndedError, match="is done already"):
            client.cancel(job_id)  # a finished job stays done, its policy stays

        bundle, meta = wait_for(lambda: received and received[0])
        assert meta["version"] == done["policy_version"] and len(received) == 1
        studio_registry = PolicyRegistry(tmp_path / "studio-policies")
        info = studio_registry.add_bundle(bundle, public)  # signed by the service's key
        action = studio_registry.load(info.version).act(np.zeros(9, np.float32))
        assert action.shape == (3,)

        # a studio that starts after the job finished still gets the newest policy
        login = bus_credentials.load_login(creds / "studio.json", "studio")
        late_session = open_session(BusConfig(mode="client", connect=[endpoint], login=login))
        late = TrainingClient(late_session)
        late_received: list[dict] = []
        late.on_policy(lambda bundle, meta: late_received.append(meta))
        hot = PolicyRegistry(tmp_path / "late-studio-policies")
        late.follow_into(hot, public_key=public)  # hot reload: added, active, no restart
        assert wait_for(lambda: late_received)[0]["version"] == info.version
        assert wait_for(lambda: hot.active()).version == info.version
        assert late.progress(job_id)["status"] == "done"  # asked from the service's SQLite
        assert sorted(j["status"] for j in late.jobs()) == [
            "done",
            "failed",
            "failed",
            "failed",
        ]  # refused ones kept
        late.close()
        late_session.close()
    finally:
        service.stop()


def test_a_killed_service_resumes_its_job_and_catches_up_on_demos(studio, signing, tmp_path):
    endpoint, _, publisher, client = studio
    data = tmp_path / "trainer"
    first_ids = publish_demos(publisher, range(5))
    service = Service(data, endpoint, tmp_path / "service.log", **signing[0])
    assert service.ready["ready"]
    job_id = client.submit({"method": "rl", "steps": 4096, "overrides": SMALL})
    wait_for(lambda: (client.progress(job_id) or {}).get("step", 0) >= 1536, timeout=90)
    service.kill()  # SIGKILL mid-job: the worker dies with it (PR_SET_PDEATHSIG)
    killed_at = client.progress(job_id)
    assert killed_at["status"] == "running" and killed_at["step"] < 4096

    later_ids = publish_demos(publisher, range(5, 12))  # published while the service is down
    service = Service(data, endpoint, tmp_path / "service.log", **signing[0])
    assert service.ready["recovered"] == [job_id]
    try:
        done = wait_for(
            lambda: (s := client.progress(job_id, refresh=True)) and s["status"] == "done" and s,
            timeout=90,
            every=0.3,
        )
        assert done["attempt"] == 2 and "resumed after a restart from checkpoint" in done["message"]
        run = data / "jobs" / job_id / "run"
        metrics = json.loads((run / "metrics.json").read_text())
        assert metrics["num_timesteps"] == 4096
        steps = [p["timesteps"] for p in metrics["curve"]]
        assert steps == sorted(set(steps)) and steps[-1] == 4096  # one curve across the crash
        wait_for(lambda: _ingested(data) >= 12, timeout=30, every=0.5)
    finally:
        service.stop()
    with DemoStore(data / "demos") as store:
        assert {r.id for r in store.list()} == set(first_ids + later_ids)


def test_a_cancelled_job_ends_its_worker_has_no_policy_and_is_not_resumed(
    studio, signing, tmp_path
):
    endpoint, _, _, client = studio
    data = tmp_path / "trainer"
    service = Service(data, endpoint, tmp_path / "service.log", **signing[0])  # could publish
    try:
        statuses: list[dict] = []
        client.on_status(statuses.append)
        policies: list[dict] = []
        client.on_policy(lambda bundle, meta: policies.append(meta))
        long_job = client.submit({"method": "rl", "steps": 10**6, "overrides": SMALL})
        behind = client.submit({"method": "rl", "steps": 1024, "overrides": SMALL})  # 1 worker
        cancelled = client.cancel(behind)  # queued: it never starts
        assert cancelled["status"] == "cancelled" and cancelled["attempt"] == 0
        wait_for(lambda: (client.progress(long_job) or {}).get("step", 0) > 0, timeout=90)
        (worker,) = workers_of(service.proc.pid)
        done = client.cancel(long_job)
        assert done["status"] == "cancelled" and done["message"] == "cancelled while running"
        assert not Path(f"/proc/{worker}").exists()  # ended and reaped before the answer
        assert workers_of(service.proc.pid) == []
        wait_for(
            lambda: any(s["job_id"] == long_job and s["status"] == "cancelled" for s in statuses)
        )
        with pytest.raises(JobEndedError, match="cancelled already") as ended:
            client.cancel(long_job)
        assert ended.value.status["status"] == "cancelled"
        with pytest.raises(JobNotFoundError):
            client.cancel("no-such-job")
        with pytest.raises(JobNotFoundError):
            client.cancel("*")
    finally:
        service.stop()
    service = Service(data, endpoint, tmp_path / "service.log", **signing[0])
    try:
        assert service.ready["recovered"] == []
        assert workers_of(service.proc.pid) == []
        # a job submitted now starts on a scheduler tick that saw the cancelled rows too: by
        # then, had the scheduler wanted to start them, it would have (one worker, FIFO)
        sentinel = client.submit({"method": "rl", "steps": 10**6, "overrides": SMALL})
        (worker,) = wait_for(lambda: workers_of(service.proc.pid), what="the new job's worker")
        assert worker_run_dir(worker).parent.name == sentinel  # the only worker: the new job's
        for job_id in (long_job, behind):
            assert client.progress(job_id, refresh=True)["status"] == "cancelled"
        assert client.cancel(sentinel)["status"] == "cancelled"
        assert policies == [] and not list((data / "policies").glob("v*"))
    finally:
        service.stop()


def _ingested(data: Path) -> int:
    import sqlite3

    with sqlite3.connect(data / "demos" / "store.sqlite") as db:
        return db.execute("SELECT count(*) FROM episodes").fetchone()[0]

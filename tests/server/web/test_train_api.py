"""`/api/train` against real Zenoh: 503 without a trainer service, 422 when the service refuses,
job records kept in service order; and the policy preview's ghost pose."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.jobs import JobStore
from server.core.preview import PolicyCache, PolicyPreview, proposed_tcp_pose
from server.web.app import create_app
from tests.closed_loop_support import untrained_policy
from tests.polling import scaled
from tests.server.conftest import make_studio


@pytest.fixture
def bus_studio(tmp_path):
    """A studio on a real Zenoh peer (loopback), waiting at most 0.5 s for a trainer."""
    endpoint = free_endpoint()
    session = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(tmp_path / "data", train_timeout_s=0.5)
    studio.attach_bus(session)
    yield studio, endpoint
    studio.close()
    session.close()


def test_without_a_bus_train_is_503_and_the_job_is_kept(client, auth, studio):
    r = client.post("/api/train", json={"method": "ref", "steps": 1000}, headers=auth)
    assert r.status_code == 503
    assert "without a Zenoh bus" in r.json()["detail"]
    (job,) = client.get("/api/train").json()  # never lost silently: kept, failed, with why
    assert job["status"] == "failed" and "without a Zenoh bus" in job["error"]
    assert client.get(f"/api/train/{job['job_id']}").json()["method"] == "ref"
    assert (studio.data_dir / "jobs" / f"{job['job_id']}.json").is_file()
    assert client.post("/api/train", json={"method": "bc"}, headers=auth).status_code == 422
    bad = {"method": "rl", "demos": [{"mode": "xr"}]}
    assert client.post("/api/train", json=bad, headers=auth).status_code == 422
    assert client.get("/api/train/nope").status_code == 404
    assert client.get("/api/policies").json() == []
    r = client.post(f"/api/train/{job['job_id']}/cancel", headers=auth)
    assert r.status_code == 409 and "is failed already" in r.json()["detail"]
    studio.jobs.create("job-left", {"method": "rl"})  # e.g. a studio crash mid-submit
    r = client.post("/api/train/job-left/cancel", headers=auth)
    assert r.status_code == 503 and "without a Zenoh bus" in r.json()["detail"]


def test_with_a_bus_but_no_trainer_service_train_is_503(bus_studio):
    studio, _ = bus_studio
    with TestClient(create_app(studio)) as client:
        auth = {"Authorization": f"Bearer {studio.token}"}
        r = client.post("/api/train", json={"method": "rl", "steps": 2048}, headers=auth)
        assert r.status_code == 503
        detail = r.json()["detail"]
        assert detail.startswith("no trainer service is reachable on the bus")
        assert "`avstudio trainer-service`" in detail
        assert client.get("/api/train").json()[0]["error"] == detail
        studio.jobs.create("job-left", {"method": "rl"})
        r = client.post("/api/train/job-left/cancel", headers=auth)
        assert r.status_code == 503 and r.json()["detail"] == detail


def test_a_job_the_service_refuses_is_422_with_its_reason(bus_studio, tmp_path):
    from trainer.service import TrainerService

    studio, endpoint = bus_studio
    session = open_session(BusConfig(mode="client", connect=[endpoint]))
    service = TrainerService(session, tmp_path / "trainer", resync_s=None)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            body = {"method": "rl", "overrides": {"hyperparameters.batch_size": 10**6}}
            r = client.post("/api/train", json=body, headers=auth)
            assert r.status_code == 422, r.text
            assert "hyperparameters.batch_size" in r.json()["detail"]
            (job,) = client.get("/api/train").json()
            assert job["status"] == "failed" and "hyperparameters.batch_size" in job["error"]
    finally:
        service.close()
        session.close()


def test_a_running_job_is_cancelled_over_rest(tmp_path):
    from tests.polling import wait_for
    from tests.trainer.support import SMALL
    from trainer.service import TrainerService

    endpoint = free_endpoint()
    bus = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(tmp_path / "data", train_timeout_s=10.0)
    studio.attach_bus(bus)
    session = open_session(BusConfig(mode="client", connect=[endpoint]))
    service = TrainerService(session, tmp_path / "trainer", resync_s=None)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            body = {"method": "rl", "steps": 10**6, "overrides": SMALL}
            job = client.post("/api/train", json=body, headers=auth).json()
            url = f"/api/train/{job['job_id']}/cancel"
            assert client.post(url).status_code == 401
            assert client.post("/api/train/nope/cancel", headers=auth).status_code == 404
            assert client.post("/api/train/.x/cancel", headers=auth).status_code == 422  # an id?
            wait_for(
                lambda: client.get(f"/api/train/{job['job_id']}").json()["progress"]["step"],
                timeout=60.0,
                what="the job's first progress",
            )
            worker = service._running[job["job_id"]].process
            r = client.post(url, headers=auth)
            assert r.status_code == 200, r.text
            assert r.json()["status"] == "cancelled" and r.json()["job_id"] == job["job_id"]
            assert not worker.is_alive() and worker.exitcode is not None
            assert client.get(f"/api/train/{job['job_id']}").json()["status"] == "cancelled"
            r = client.post(url, headers=auth)
            assert r.status_code == 409 and "is cancelled already" in r.json()["detail"]
            assert service.status(job["job_id"])["status"] == "cancelled"
            assert service.registry.list() == [] and client.get("/api/policies").json() == []
    finally:
        service.close()
        session.close()
        studio.close()
        bus.close()


def test_job_records_follow_the_service_in_its_own_order(tmp_path):
    jobs = JobStore(tmp_path / "jobs")
    seen: list[tuple[str, int]] = []
    jobs.add_listener(lambda j: seen.append((j["status"], j["progress"]["step"])))
    jobs.create("job-a", {"method": "ref", "steps": 4096})
    base = {"job_id": "job-a", "method": "ref", "total": 4096}
    jobs.apply(base | {"status": "queued", "step": 0, "updated_at": 1.0})
    jobs.apply(base | {"status": "running", "step": 1024, "eta_s": 3.0, "updated_at": 3.0})
    jobs.apply(base | {"status": "running", "step": 512, "updated_at": 2.0})  # late: ignored
    job = jobs.get("job-a")
    assert job["status"] == "running" and job["progress"]["step"] == 1024
    assert job["progress"]["eta_s"] == 3.0
    done = base | {"status": "done", "step": 4096, "success": 0.5, "updated_at": 4.0}
    jobs.apply(done | {"policy_version": "v0001-ref-12345678", "mean_reward": 0.7})
    job = jobs.get("job-a")
    assert job["status"] == "done" and job["policy_version"] == "v0001-ref-12345678"
    assert job["progress"]["mean_reward"] == 0.7 and job["progress"]["success"] == 0.5
    assert seen == [("queued", 0), ("running", 1024), ("done", 4096)]  # the late one: no news
    jobs.apply({"job_id": "job-b", "status": "queued", "method": "rl", "updated_at": 5.0})
    assert [j["job_id"] for j in jobs.list()] == ["job-a", "job-b"]  # another client's job
    assert jobs.apply({"job_id": "../x", "status": "done"}) is None


def test_the_ghost_is_the_pose_the_policy_action_steps_to(studio, tmp_path):
    info = untrained_policy(studio.policies, tmp_path)
    studio.policies.activate(info.version)
    cache = PolicyCache(studio.policies)
    session = studio.create_session(mode="vr", operator="ann", seed=3)
    got: list[tuple] = []
    ready = threading.Event()

    def on_pose(position, wxyz, version):
        got.append((position, wxyz, version))
        ready.set()

    preview = PolicyPreview(cache, session.env, on_pose)
    try:
        for _ in range(5):  # a few steps along the policy's own actions
            ready.clear()
            obs, state = session.observation_and_replay_state()
            preview.request(obs, state[:3], state[3:7])
            assert ready.wait(scaled(30))
            position, wxyz, version = got[-1]
            assert version == info.version
            action = cache.get().act(obs)
            assert np.allclose(proposed_tcp_pose(session.env, action)[0], position)
            after = session.submit_action(action, "policy").result(scaled(5))
            assert after["step"] >= 1
            _, stepped = session.observation_and_replay_state()
            np.testing.assert_allclose(stepped[:3], position, atol=1e-12)
            np.testing.assert_allclose(stepped[3:7], wxyz, atol=1e-12)
        assert preview.last_act_ms is not None  # its speed is not a behaviour to assert
    finally:
        preview.close()


def test_a_viser_tab_shows_the_ghost_once_a_policy_is_active(studio, tmp_path):
    from server.viser.app import ViserFrontend
    from server.viser.protocol import ViserProtocolClient

    frontend = ViserFrontend(studio, host="127.0.0.1", port=0)
    session = studio.create_session(mode="vr", operator="ann", seed=1)
    client = ViserProtocolClient(
        frontend.port,
        search=f"?session={session.id}",
        headers=frontend.relay_headers,
        timeout=scaled(30),
    )
    try:
        client.wait_for(lambda x: x.get("name") == "/scene/ghost/gripper")
        mark = client.mark()
        info = untrained_policy(studio.policies, tmp_path)
        studio.policies.activate(info.version)
        studio.policy_changed()  # what the hot reload and POST .../activate do
        shown = client.wait_for(
            lambda x: x.get("name") == "/scene/ghost" and x.get("visible") is True, start=mark
        )
        assert shown["type"] == "SetSceneNodeVisibilityMessage"
        client.wait_for(lambda x: "New policy" in str(x.get("props", x)), start=mark)
    finally:
        client.close()
        studio.viser = None
        frontend.stop()

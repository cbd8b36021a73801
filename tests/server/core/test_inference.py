"""The inference runner: a barely trained policy's failed grasps become faults in the queue and
on Zenoh (real loopback sessions), success statistics per version, 409 without a policy."""

from __future__ import annotations

import json
import queue
import time

import pytest
from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.inference import InferenceRun
from server.web.app import create_app
from tests.demos_store.conftest import wait_routed
from tests.polling import scaled
from tests.server.conftest import make_studio
from tests.server.tiny_policy import add_policy
from twin.snapshot import Snapshot

WAIT_S = scaled(60.0)


def wait_run(client: TestClient, run_id: str) -> dict:
    """The run once finished (the runner's own condition, no polling)."""
    client.app.state.studio.inference.wait(run_id, WAIT_S)
    return client.get(f"/api/inference/{run_id}").json()


def test_without_an_active_policy_it_is_409_with_the_way_out(client, auth):
    response = client.post("/api/inference", json={"episodes": 2}, headers=auth)
    assert response.status_code == 409
    assert (
        "activate a policy first: POST /api/policies/{version}/activate"
        in (response.json()["detail"])
    )
    assert client.post("/api/inference", json={"episodes": 2}).status_code == 401
    assert client.get("/api/inference").json() == []
    assert client.get("/api/inference/inf-nope").status_code == 404
    assert client.get("/api/inference/stats").json() == []
    png = client.get("/api/inference/stats.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "body",
    [
        {},
        {"episodes": 0},
        {"episodes": "many"},
        {"episodes": 2, "continuous": True},
        {"continuous": True, "seed": 3},
        {"episodes": 2, "seed": -1},
        {"episodes": 2, "required_demos": 0},
        {"episodes": 2, "speed": 9},
    ],
)
def test_bad_bodies_are_422(client, auth, body):
    response = client.post("/api/inference", json=body, headers=auth)
    assert response.status_code == 422, response.text
    assert response.json()["detail"]


def test_failures_become_faults_in_the_queue_and_on_zenoh(tmp_path):
    endpoint = free_endpoint()
    bus = open_session(BusConfig(listen=[endpoint]))
    listener = open_session(BusConfig(connect=[endpoint]))
    arrived: queue.Queue = queue.Queue()
    sub = listener.declare_subscriber("avstudio/faults/*", lambda s: arrived.put(s))
    studio = make_studio(tmp_path / "data")
    try:
        studio.attach_bus(bus, "avstudio")
        assert wait_routed(bus, "avstudio/faults/probe")
        version = add_policy(studio)
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            body = {"episodes": 3, "seed": 2_000_100, "perception": False, "required_demos": 4}
            response = client.post("/api/inference", json=body, headers=auth)
            assert response.status_code == 202, response.text
            run = response.json()
            assert run["status"] in ("queued", "running") and run["policy_version"] == version
            run = wait_run(client, run["id"])
            assert run["status"] == "done" and run["done"] == 3
            assert len(run["faults"]) == 3 - run["successes"] >= 1  # barely trained: it fails

            queued = {f["id"]: f for f in client.get("/api/faults").json()}
            for fault_id in run["faults"]:
                fault = queued[fault_id]
                assert fault["status"] == "open" and fault["policy_version"] == version
                assert fault["required_demos"] == 4
                rollout = client.get(f"/api/demos/{fault['rollout_episode_id']}").json()
                assert rollout["mode"] == "rollout" and rollout["policy_version"] == version
                episode = studio.store.get(fault["rollout_episode_id"])
                assert set(episode.labels.tolist()) == {0}  # robot steps
                assert episode.extra["step_sources"] == ["policy"] * len(episode.actions)
                blob, meta = studio.store.get_scene(fault["scene_id"])
                assert meta["inference_run"] == run["id"] and "n_points" not in meta
                snapshot = Snapshot.from_bytes(blob)
                assert snapshot.target >= 0  # a loadable twin snapshot: the start of the episode
                env = studio.make_env(snapshot)
                obs, _ = env.reset(options={"snapshot": snapshot})
                assert obs[0:3].tolist() == pytest.approx(episode.observations[0][0:3].tolist())
                env.close()

            published = {}
            deadline = time.monotonic() + scaled(10)
            while len(published) < len(run["faults"]) and time.monotonic() < deadline:
                sample = arrived.get(timeout=max(0.01, deadline - time.monotonic()))
                record = json.loads(sample.payload.to_bytes())
                assert str(sample.key_expr) == f"avstudio/faults/{record['id']}"
                published[record["id"]] = record
            assert set(published) == set(run["faults"])
            record = published[run["faults"][0]]
            assert record["policy_version"] == version and record["status"] == "open"
            assert record["meta"]["inference_run"] == run["id"]

            stats = client.get("/api/inference/stats").json()
            assert [s["policy_version"] for s in stats] == [version]
            assert stats[0]["episodes"] == 3 and stats[0]["faults"] == len(run["faults"])
    finally:
        sub.undeclare()
        studio.close()
        listener.close()
        bus.close()


def test_statistics_per_version_a_plot_and_a_fused_fault_scene(client, auth, studio):
    first = add_policy(studio, version="v0001-rl-first")
    body = {"episodes": 2, "seed": 2_000_200, "perception": False}
    a = client.post("/api/inference", json=body, headers=auth).json()
    second = add_policy(studio, version="v0002-rl-second")  # activated: the next run uses it
    b = client.post("/api/inference", json={"episodes": 1, "seed": 2_000_300}, headers=auth)
    assert b.status_code == 202
    a, b = wait_run(client, a["id"]), wait_run(client, b.json()["id"])
    assert a["policy_version"] == first and a["versions"] == {first: 2}
    assert b["policy_version"] == second and b["versions"] == {second: 1}

    stats = {s["policy_version"]: s for s in client.get("/api/inference/stats").json()}
    assert list(stats) == [first, second]
    assert stats[first]["episodes"] == 2 and stats[second]["episodes"] == 1
    for s in stats.values():
        low, high = s["wilson_95"]
        assert 0 <= low <= s["success_rate"] <= high <= 1
        assert s["successes"] == s["episodes"] - s["faults"]
        assert 0 < s["mean_length"] <= 200
    png = client.get("/api/inference/stats.png")
    assert png.headers["content-type"] == "image/png" and len(png.content) > 5000

    assert b["faults"]  # this seed fails; perception on (the default): a fused AV scene
    fault = client.get(f"/api/faults/{b['faults'][0]}").json()
    _, meta = studio.store.get_scene(fault["scene_id"])
    assert meta["n_points"] > 1000 and meta["n_estimates"] >= 1
    av = client.post(
        "/api/sessions",
        json={"mode": "av", "operator": "ana", "fault_id": fault["id"]},
        headers=auth,
    )
    assert av.status_code == 201, av.text
    assert client.get(f"/api/sessions/{av.json()['id']}/cloud", headers=auth).status_code == 200


def test_a_continuous_run_goes_until_stopped_and_only_one_at_a_time(client, auth, studio):
    version = add_policy(studio)
    body = {"continuous": True, "perception": False}
    run = client.post("/api/inference", json=body, headers=auth).json()
    again = client.post("/api/inference", json=body, headers=auth)
    assert again.status_code == 409 and run["id"] in again.json()["detail"]
    # an on-demand run goes first and finishes while the continuous one is going
    one = client.post(
        "/api/inference", json={"episodes": 1, "perception": False}, headers=auth
    ).json()
    assert wait_run(client, one["id"])["status"] == "done"
    stopped = client.post(f"/api/inference/{run['id']}/stop", headers=auth)
    assert stopped.status_code == 200
    run = wait_run(client, run["id"])
    assert run["status"] == "stopped" and run["continuous"] and run["episodes"] is None
    assert run["versions"].get(version, 0) == run["done"]
    assert client.post(f"/api/inference/{run['id']}/stop", headers=auth).status_code == 409


def test_runs_outlive_a_restart_and_a_crashed_run_comes_back_interrupted(tmp_path):
    data = tmp_path / "data"
    studio = make_studio(data)
    try:
        add_policy(studio)
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            body = {"episodes": 2, "seed": 2_000_200, "perception": False}
            done = wait_run(
                client, client.post("/api/inference", json=body, headers=auth).json()["id"]
            )
            assert done["status"] == "done"
            # what a crash leaves behind: a run saved as running, never closed
            crashed = InferenceRun(
                id="inf-crashed0001", episodes=5, seed=None, perception=False,
                required_demos=10, policy_version=done["policy_version"], status="running", done=1,
            )  # fmt: skip
            studio.inference.stats.save_run(crashed.record())
    finally:
        studio.close()

    studio = make_studio(data)  # the restarted studio, same data directory
    try:
        with TestClient(create_app(studio)) as client:
            runs = {r["id"]: r for r in client.get("/api/inference").json()}
            assert runs[done["id"]] == done  # same record, same figures
            back = client.get("/api/inference/inf-crashed0001").json()
            assert back["status"] == "interrupted" and back["done"] == 1 and back["error"]
            auth = {"Authorization": f"Bearer {studio.token}"}
            assert (
                client.post("/api/inference/inf-crashed0001/stop", headers=auth).status_code == 409
            )
    finally:
        studio.close()

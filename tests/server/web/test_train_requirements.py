"""Before submit: what a method's demos need (`GET /api/train/requirements`), the operator's demo
selection on `POST /api/train`, and a job that fails for want of demos says so in words."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from demos_store.synthetic import synthetic_episode
from server.web.app import create_app
from tests.polling import wait_for
from tests.server.conftest import make_studio

URL = "/api/train/requirements"


@pytest.fixture
def one_demo(studio) -> None:
    """The issue's day one: a fresh studio's defaults and one accepted VR demo."""
    studio.store.put(synthetic_episode(5, seed=0, mode="vr"), status="accepted")


def test_ref_on_day_one_says_what_is_missing(client, seeded, one_demo):
    r = client.get(URL, params={"method": "ref"})
    assert r.status_code == 200, r.text
    ref = r.json()
    assert not ref["ready"] and ref["strict"] and ref["total"] == 1
    assert [(p["limit"], p["have"], p["missing"]) for p in ref["parts"]] == [
        (100, 1, 99),
        (250, 0, 250),
    ]
    assert ref["message"].startswith(
        "REF needs 100 accepted random-scene VR demos (you have 1: record 99 more)"
    )
    assert ref["message"].endswith("Or train on what there is (1 demo).")
    there = client.get(URL, params={"method": "rl_il", "selection": "available"}).json()
    assert there["ready"] and not there["strict"] and there["total"] == 1
    assert there["message"].startswith("RL-IL trains on what there is: 1 of 350")
    faults = client.get(URL, params={"method": "ref", "selection": "faults"}).json()
    assert not faults["ready"] and "at least one demo" in faults["message"]
    rl = client.get(URL, params={"method": "rl", "selection": "faults"}).json()
    assert rl["ready"] and not rl["uses_demos"] and rl["parts"] == []


def test_bad_requirements_and_selections_are_422(client, auth):
    assert client.get(URL).status_code == 422  # method is required
    assert client.get(URL, params={"method": "bc"}).status_code == 422
    assert client.get(URL, params={"method": "ref", "selection": "most"}).status_code == 422
    bad = {"method": "ref", "selection": "most"}
    assert client.post("/api/train", json=bad, headers=auth).status_code == 422
    both = {"method": "ref", "selection": "faults", "demos": [{"mode": "vr"}]}
    r = client.post("/api/train", json=both, headers=auth)
    assert r.status_code == 422 and "not both" in r.json()["detail"]
    assert client.get("/api/train").json() == []  # refused before any record


def test_the_selection_becomes_the_jobs_demos(client, auth):
    """No bus here (503), but the record keeps what the job would have asked the trainer."""
    r = client.post("/api/train", json={"method": "ref", "selection": "available"}, headers=auth)
    assert r.status_code == 503
    (job,) = client.get("/api/train").json()
    assert job["selection"] == "available" and job["strict_demos"] is False
    assert [(d["mode"], d["fault"], d["limit"]) for d in job["demos"]] == [
        ("vr", False, 100),
        ("av", True, 250),
    ]


def test_a_job_without_its_demos_fails_in_operator_words(tmp_path):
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
            r = client.post("/api/train", json={"method": "ref", "steps": 2048}, headers=auth)
            assert r.status_code == 202, r.text
            url = f"/api/train/{r.json()['job_id']}"
            job = wait_for(
                lambda: (j := client.get(url).json())["status"] == "failed" and j,
                timeout=120.0,
                what="the job to fail for want of demos",
            )
            assert job["error"].startswith("REF needs 100 accepted random-scene VR demos")
            assert "strict" not in job["error"] and "Error:" not in job["error"]
    finally:
        service.close()
        session.close()
        studio.close()
        bus.close()

"""Every shipped method config is selectable: ``GET /api/train/methods`` lists them with their
descriptions, a real trainer service queues a job of each, and an unknown one is a 422 that
names the valid ones."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.web.app import create_app
from tests.server.conftest import make_studio
from trainer.config import load_config

CONFIGS = Path(__file__).resolve().parents[3] / "configs"
SHIPPED = sorted(p.stem for p in CONFIGS.glob("*.yaml"))
URL = "/api/train/methods"


def test_the_methods_are_the_shipped_configs_with_their_descriptions(client):
    r = client.get(URL)
    assert r.status_code == 200, r.text
    listed = r.json()
    names = [m["name"] for m in listed]
    assert names[:3] == ["ref", "rl_il", "rl"]  # the paper's first, as the start page had them
    assert names[3:] == sorted(names[3:]) and sorted(names) == SHIPPED
    assert {"rl_il_qfilter", "ref_dapg", "ref_kickstart", "ref_jsrl", "rlpd"} <= set(names)
    for method in listed:
        config = load_config(CONFIGS / f"{method['name']}.yaml")  # each one is a valid config
        assert method["description"] == config.description and method["description"]
        assert method["trainer_type"] == config.trainer_type
    assert {m["name"]: m["trainer_type"] for m in listed}["rlpd"] == "sac"


def test_every_method_has_requirements_and_an_unknown_one_is_named_off(client, auth):
    for name in SHIPPED:
        r = client.get("/api/train/requirements", params={"method": name})
        assert r.status_code == 200, (name, r.text)
        need = r.json()
        assert need["method"] == name and need["uses_demos"] == (name != "rl")
    for bad in ("bc", "paper", "RL", "x" * 40):
        for r in (
            client.post("/api/train", json={"method": bad}, headers=auth),
            client.get("/api/train/requirements", params={"method": bad}),
        ):
            assert r.status_code == 422, (bad, r.text)
            detail = r.json()["detail"]
            assert detail.startswith(f"unknown method {bad!r}: the methods are ref, rl_il, rl, ")
            assert all(name in detail for name in SHIPPED)
    assert client.post("/api/train", json={"method": "x" * 65}, headers=auth).status_code == 422
    assert client.post("/api/train", json={"method": ""}, headers=auth).status_code == 422
    assert client.get("/api/train").json() == []  # refused before any record


def test_a_trainer_service_queues_a_job_of_every_method(tmp_path):
    """The studio's list and the service's configs agree: each method is accepted (202) and
    queued. The service runs no worker (``workers=0``): the queue is what is under test."""
    from trainer.service import TrainerService

    endpoint = free_endpoint()
    bus = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(tmp_path / "data", train_timeout_s=10.0)
    studio.attach_bus(bus)
    session = open_session(BusConfig(mode="client", connect=[endpoint]))
    service = TrainerService(session, tmp_path / "trainer", resync_s=None, workers=0)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            names = [m["name"] for m in client.get(URL).json()]
            jobs = {}
            for name in names:
                body = {"method": name, "steps": 4096, "selection": "available"}
                r = client.post("/api/train", json=body, headers=auth)
                assert r.status_code == 202, (name, r.text)
                assert r.json()["method"] == name
                jobs[r.json()["job_id"]] = name
            for job_id, name in jobs.items():
                assert service.status(job_id)["status"] == "queued", name
                r = client.post(f"/api/train/{job_id}/cancel", headers=auth)
                assert r.status_code == 200 and r.json()["status"] == "cancelled", r.text
            assert {j["method"] for j in client.get("/api/train").json()} == set(names)
    finally:
        service.close()
        session.close()
        studio.close()
        bus.close()

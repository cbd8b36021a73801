"""A job's status while its trainer service is gone, and after it resumes (issue 17, item 6).

Real parts: a studio on a real Zenoh peer, a real `TrainerService` (its worker process trains
the tests' reach env) on a client session; the service is closed mid-job (its liveliness
token goes, the job stays `running` in its rows) and started again on the same folder.
"""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.web.app import create_app
from tests.polling import wait_for
from tests.server.conftest import make_studio
from tests.trainer.support import SMALL
from trainer.service import TrainerService


def newest_checkpoint(run: Path) -> int:
    return max(int(p.stem.split("_")[-1]) for p in (run / "checkpoints").glob("step_*.zip"))


def test_a_job_of_a_gone_service_says_so_and_a_resume_shows_its_own_progress(tmp_path):
    endpoint = free_endpoint()
    bus = open_session(BusConfig(listen=[endpoint]))
    studio = make_studio(tmp_path / "data", train_timeout_s=10.0)
    studio.attach_bus(bus)
    records: list[dict] = []
    studio.jobs.add_listener(records.append)
    session = open_session(BusConfig(mode="client", connect=[endpoint]))
    data = tmp_path / "trainer"
    service = TrainerService(session, data, resync_s=None)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            body = {"method": "rl", "steps": 10**6, "overrides": SMALL}
            job_id = client.post("/api/train", json=body, headers=auth).json()["job_id"]
            url = f"/api/train/{job_id}"
            run = data / "jobs" / job_id / "run"

            def trained() -> dict | None:
                job = client.get(url).json()
                ok = job["progress"].get("eta_s") and list(run.glob("checkpoints/step_*.zip"))
                return job if ok else None

            before = wait_for(trained, timeout=120, what="a checkpoint and a reported ETA")
            assert before["service_unreachable_since"] is None
            service.close()  # the heartbeat stops; the job stays running in the service's rows
            gone = wait_for(
                lambda: (j := client.get(url).json()).get("service_unreachable_since") and j,
                what="the record to say the service is unreachable",
            )
            assert gone["status"] == "running"
            assert gone["message"].startswith("trainer service unreachable since ")
            listed = {j["job_id"]: j for j in client.get("/api/train").json()}
            assert listed[job_id]["message"] == gone["message"]
            resume_step = newest_checkpoint(run)  # nothing trains meanwhile

            service = TrainerService(session, data, resync_s=None)  # back: the job resumes
            back = wait_for(
                lambda: (
                    (j := client.get(url).json())["attempt"] == 2
                    and j["service_unreachable_since"] is None
                    and j
                ),
                timeout=60,
                what="the resumed attempt, reachable again",
            )
            assert back["status"] == "running"
            first = wait_for(  # listeners are told just after the record is written
                lambda: next((r for r in records if r["attempt"] == 2), None),
                what="the resumed attempt's first record for listeners",
            )
            assert first["progress"]["step"] == resume_step  # where it resumes, not where it was
            assert first["progress"]["eta_s"] is None and first["progress"]["fps"] is None
            assert client.post(f"{url}/cancel", headers=auth).json()["status"] == "cancelled"
    finally:
        service.close()
        session.close()
        studio.close()
        bus.close()

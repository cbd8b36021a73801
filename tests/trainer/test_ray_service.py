"""`avstudio trainer-service --backend ray`: a job runs as a Ray task (issue 19).

The service starts a local Ray instance (1 CPU), takes a job over the bus as usual, and the job
trains in a Ray worker, not in a local worker process of the service. What comes back is data:
the run folder holds the policy as safetensors + `policy.json` and no SB3 zip, the registry
has the version, and the job's progress reports reached the bus through the board actor.
"""

from __future__ import annotations

import functools

import pytest

from tests.polling import wait_for as _wait_for
from tests.trainer.support import SMALL, Service, workers_of
from tests.trainer.test_service import creds, signing, studio  # noqa: F401 (fixtures)
from trainer.policies import PolicyRegistry

# real processes and training, not the unit tier (tests/conftest.py: make test, not test-fast)
pytestmark = [pytest.mark.process, pytest.mark.slow]

wait_for = functools.partial(_wait_for, timeout=180.0)  # Ray's start, then a training job


def test_a_job_trains_as_a_ray_task_and_comes_back_as_data(studio, signing, tmp_path):  # noqa: F811
    endpoint, _, _, client = studio
    data = tmp_path / "trainer"
    service = Service(data, endpoint, tmp_path / "service.log", ("--backend", "ray"), **signing[0])
    try:
        job_id = client.submit({"method": "rl", "steps": 1024, "seed": 1, "overrides": SMALL})
        seen = []

        def done() -> dict | None:
            status = client.progress(job_id)
            seen.append(status)
            return status if status and status["status"] == "done" else None

        final = wait_for(done, every=0.2, what="the Ray job to finish")
        assert workers_of(service.proc.pid) == []  # no local worker process trained it
    finally:
        service.stop()
    assert final["step"] == 1024 and final["policy_version"].startswith("v0001-rl-")
    assert any(s and s["status"] == "running" and s.get("step") for s in seen)
    run = data / "jobs" / job_id / "run"
    assert (run / "policy.safetensors").is_file() and (run / "policy.json").is_file()
    assert not list(run.rglob("*.zip"))  # SB3 zips stay on the node that wrote them
    registry = PolicyRegistry(data / "policies")
    assert registry.get(final["policy_version"]).version == final["policy_version"]

"""The trainer service publishes a job's validated policy, its validation figure in the meta."""

from __future__ import annotations

import functools
import io
import json
import zipfile

import pytest

from demos_store import credentials as bus_credentials
from demos_store.bus import BusConfig, free_endpoint, open_session
from tests.polling import wait_for as _wait_for
from tests.trainer.support import SMALL, Service
from trainer.policies import PolicyRegistry
from trainer.service_client import TrainingClient
from trainer.signing import load_public_key

pytestmark = pytest.mark.slow  # real processes and training: make test, not test-fast
wait_for = functools.partial(_wait_for, timeout=120.0)  # a training job takes its time
VALIDATED = {"validation.checkpoint_every": 512, "validation.episodes": 5}


def test_the_published_policy_is_the_validated_checkpoint(tmp_path):
    creds = tmp_path / "studio-data" / "credentials"
    bus_credentials.make(creds)
    endpoint = free_endpoint()
    dictionary = str(bus_credentials.dictionary_path(creds))
    session = open_session(BusConfig(listen=[endpoint], dictionary_file=dictionary))
    client = TrainingClient(session, timeout_s=10.0)
    env = {"AVSTUDIO_CREDENTIALS": str(creds / "trainer.json")}
    service = Service(tmp_path / "trainer", endpoint, tmp_path / "service.log", **env)
    try:
        received: list[tuple[bytes, dict]] = []
        client.on_policy(lambda bundle, meta: received.append((bundle, meta)))
        job_id = client.submit(
            {"method": "rl", "steps": 2048, "seed": 0, "overrides": SMALL | VALIDATED}
        )
        done = wait_for(lambda: (s := client.progress(job_id)) and s["status"] == "done" and s)
        bundle, meta = wait_for(lambda: received and received[0])
        assert meta["version"] == done["policy_version"]
        run = tmp_path / "trainer" / "jobs" / job_id / "run"
        deployed = json.loads((run / "metrics.json").read_text())["deployed"]
        assert deployed["selected"] == "validated" and deployed["validation_episodes"] == 5
        assert meta["metrics"]["deployed_step"] == deployed["timesteps"]
        assert meta["metrics"]["validation_success"] == deployed["validation_success"]
        with zipfile.ZipFile(io.BytesIO(bundle)) as z:
            assert json.loads(z.read("meta.json"))["deployed"] == deployed
            assert z.read("policy.safetensors") == (run / "best/policy.safetensors").read_bytes()
        studio = PolicyRegistry(tmp_path / "studio-policies")
        info = studio.add_bundle(bundle, load_public_key(creds / "policy-signing.pub"))
        assert info.metrics["validation_success"] == deployed["validation_success"]
    finally:
        service.stop()
        client.close()
        session.close()

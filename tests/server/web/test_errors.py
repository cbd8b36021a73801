"""Errors map to HTTP by package root (server.web.errors); a bare ValueError is a bug (500)."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import BaseModel

from demos_store import BlobError, NotFoundError, SelectionError
from demos_store.errors import ReadOnlyStoreError
from server.core.errors import Conflict, StudioError, TooLarge
from server.core.teleop import TeleopError
from server.web import errors
from trainer.config import ConfigError
from trainer.policy_errors import PolicyError, PolicyNotFoundError
from twin.parts import PartError
from twin.perception import PerceptionError

RAISED: dict[str, tuple[Exception, int]] = {
    "studio": (StudioError("plain"), 400),
    "conflict": (Conflict("busy"), 409),
    "too-large": (TooLarge("big"), 413),
    "teleop": (TeleopError("key 'Q' is not in the keymap"), 422),
    "store-missing": (NotFoundError("no episode 'x'"), 404),
    "store-damaged": (BlobError("checksum"), 409),
    "store-selection": (SelectionError("too few"), 422),
    "store-read-only": (ReadOnlyStoreError("read-only"), 503),
    "twin-part": (PartError("unknown part 'gear'"), 422),
    "twin-perception": (PerceptionError("no points"), 422),
    "trainer-config": (ConfigError("rl.yaml", [("lr", "must be > 0")]), 422),
    "policy-missing": (PolicyNotFoundError("no version 'v9'"), 404),
    "policy-damaged": (PolicyError("damaged"), 409),
}


class Body(BaseModel):
    n: int


@pytest.fixture(scope="module")
def client() -> TestClient:
    app = FastAPI()
    errors.install(app)
    app.add_middleware(errors.CatchAll)

    @app.get("/raise/{name}")
    def raise_one(name: str) -> None:
        if name == "value-error":
            raise ValueError("an internal bug, not the client's input")
        raise RAISED[name][0]

    @app.post("/body")
    def body(payload: Body) -> int:
        return payload.n

    return TestClient(app, raise_server_exceptions=False)


@pytest.mark.parametrize("name", sorted(RAISED))
def test_each_package_root_maps_to_its_status(client: TestClient, name: str) -> None:
    exc, status = RAISED[name]
    answer = client.get(f"/raise/{name}")
    assert answer.status_code == status, answer.text
    assert str(exc) in answer.json()["detail"]


def test_a_bare_value_error_is_an_internal_error_not_a_422(client: TestClient) -> None:
    answer = client.get("/raise/value-error")
    assert answer.status_code == 500
    assert answer.json()["detail"].startswith("internal error (ValueError)")
    assert "bug" not in answer.text  # the message stays in the log


def test_request_validation_stays_422(client: TestClient) -> None:
    assert client.post("/body", json={"n": "not a number"}).status_code == 422

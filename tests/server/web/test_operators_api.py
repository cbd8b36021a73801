"""``GET /api/operators``: the effort accounting of a real studio (store, registry, inference)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.web.app import create_app
from tests.demos_store.effort_store import build_history
from tests.server.conftest import make_studio
from tests.server.effort_fixture import VR, add_versions, register


@pytest.fixture
def effort_client(tmp_path: Path) -> Iterator[TestClient]:
    data = build_history(tmp_path / "data")
    add_versions(data)
    studio = make_studio(data)
    try:
        with TestClient(create_app(studio)) as c:
            yield c
    finally:
        studio.close()


def test_operators_and_versions(effort_client: TestClient) -> None:
    body = effort_client.get("/api/operators").json()
    rows = {o["operator"]: o for o in body["operators"]}
    assert [o["operator"] for o in body["operators"]] == ["bob", "cat", "ana"]
    assert rows["bob"]["human_s"] == pytest.approx(120.0)
    assert (rows["bob"]["faults_cleared"], rows["bob"]["claim_to_accept_s"]) == (1, 120.0)
    assert rows["ana"]["timing"] == {"recording": 1, "wall_time": 1, "steps": 1}
    first, ref = body["versions"]
    assert first["success_rate"] == 0.2 and first["success_gain"] is None
    assert ref["baseline_version"] == first["version"] and ref["demos"] == 3
    assert ref["success_gain"] == pytest.approx(0.3)
    assert ref["gain_per_human_hour"] == pytest.approx(7.2)
    assert ref["gain_per_new_human_hour"] == pytest.approx(9.0)
    assert body["totals"]["operators"] == 3 and body["totals"]["faults_cleared"] == 1


def test_one_operator_and_an_unknown_one(effort_client: TestClient) -> None:
    bob = effort_client.get("/api/operators/bob").json()
    assert bob["operator"]["operator"] == "bob"
    assert [e["id"] for e in bob["episodes"]] == ["bob-2", "bob-1"]  # newest first
    assert [e["human_s"] for e in bob["episodes"]] == [pytest.approx(40.0), pytest.approx(80.0)]
    assert [v["version"] for v in bob["versions"]] == ["v0002-ref-effort02"]
    missing = effort_client.get("/api/operators/nobody")
    assert missing.status_code == 404 and "nobody" in missing.json()["detail"]
    assert effort_client.get("/api/operators/" + "x" * 129).status_code == 422


def test_a_version_with_an_unreadable_date_is_placed_by_its_file(tmp_path: Path) -> None:
    data = build_history(tmp_path / "data")
    register(data, "v0001-odd-effort09", "last tuesday", [VR])
    studio = make_studio(data)
    try:
        with TestClient(create_app(studio)) as c:
            [version] = c.get("/api/operators").json()["versions"]
    finally:
        studio.close()
    meta = data / "policies" / "v0001-odd-effort09" / "meta.json"
    assert version["created_at"] == meta.stat().st_mtime  # not +inf: the answer stays JSON
    assert version["demos"] == 1  # every VR demo of the history was made before the file

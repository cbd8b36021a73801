"""Hostile inputs to the REST API: each a 4xx at once, the studio and its sessions unharmed.

Huge or non-finite targets (issue 13 #7), ids and offsets that used to be 500s (#8), the session
cap under parallel creates (#6), operator names and notes that are not printable text (#10).
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from server.core.errors import Conflict
from server.core.teleop import TeleopError
from tests.polling import scaled
from tests.server.conftest import make_studio


def _session(client, auth) -> dict:
    r = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth)
    assert r.status_code == 201, r.text
    return r.json()


@pytest.mark.parametrize(
    "target",
    [
        {"position": [0.5e308, 0, 0.1], "wxyz": [1, 0, 0, 0]},
        {"position": [-1e308, 1e308, 0.1], "wxyz": [1, 0, 0, 0]},
        {"position": [11.0, 0, 0.1], "wxyz": [1, 0, 0, 0]},
        {"position": [0, 0, 0.1], "wxyz": [1e-300, 0, 0, 0]},
    ],
)
def test_a_huge_target_is_refused_at_once_and_the_session_keeps_stepping(
    client, auth, caplog, target
):
    session = _session(client, auth)
    sid = session["id"]
    r = client.post(f"/api/sessions/{sid}/teleop", json={"target": target}, headers=auth)
    assert r.status_code == 422, r.text
    assert "position" in r.json()["detail"] or "wxyz" in r.json()["detail"]
    step = client.post(f"/api/sessions/{sid}/teleop", json={"key": "I"}, headers=auth)
    assert step.status_code == 200
    state = step.json()["state"]
    assert state["step"] == session["state"]["step"] + 1
    assert all(np.isfinite(state["tcp"]["position"])) and all(np.isfinite(state["tcp"]["wxyz"]))
    assert "control tick failed" not in caplog.text


def test_a_large_but_finite_quaternion_is_normalised(client, auth):
    sid = _session(client, auth)["id"]
    tcp = client.get(f"/api/sessions/{sid}", headers=auth).json()["state"]["tcp"]
    wxyz = [v * 1e300 for v in tcp["wxyz"]]
    body = {"target": {"position": tcp["position"], "wxyz": wxyz}}
    assert client.post(f"/api/sessions/{sid}/teleop", json=body, headers=auth).status_code == 200


def test_every_target_source_is_checked_before_the_loop(studio, caplog):
    """The viser gizmo and the XR clutch call set_target directly: the same refusal."""
    session = studio.create_session(mode="vr", operator="a")
    caplog.set_level(logging.WARNING)
    identity = np.eye(3)
    for position, rotation in (
        ([0.5e308, 0, 0.1], identity),
        ([np.nan, 0, 0.1], identity),
        ([0, 0, 0.1], np.full((3, 3), 1e308)),
        ([0, 0, 0.1], np.zeros((3, 3))),
        ([0, 0], identity),
    ):
        with pytest.raises(TeleopError):
            session.set_target(position, rotation, "mouse")
    assert session.submit_key("I").result(scaled(30))["step"] == 1
    assert "control tick failed" not in caplog.text


@pytest.mark.parametrize(
    "path",
    [
        "/api/demos?offset=9223372036854775808",
        "/api/demos?offset=-1",
        "/api/demos?limit=9223372036854775808",
        "/api/train/" + "j" * 300,
        "/api/train/.hidden",
        "/api/demos/" + "d" * 300,
        "/api/demos/a.b",
        "/api/demos/a%00b/download",
        "/api/faults/" + "f" * 300,
        "/api/scenes/" + "s" * 300,
        "/api/scenes/a%20b/thumbnail.png",
        "/api/sessions/" + "x" * 300,
        "/api/inference/" + "r" * 300,
    ],
)
def test_malformed_ids_and_offsets_are_422_not_500(client, auth, path):
    r = client.get(path, headers=auth)
    assert r.status_code == 422, r.text
    assert r.json()["detail"]


def test_the_largest_offset_is_an_empty_page(client):
    assert client.get("/api/demos", params={"offset": 10**9}).json() == []


@pytest.mark.parametrize(
    ("method", "path"),
    [
        ("post", "/api/train/" + "j" * 300 + "/cancel"),
        ("post", "/api/policies/" + "v" * 300 + "/activate"),
        ("post", "/api/demos/" + "d" * 300 + "/accept"),
        ("delete", "/api/sessions/" + "x" * 300),
        ("post", "/api/inference/" + "r" * 300 + "/stop"),
    ],
)
def test_malformed_ids_in_mutations_are_422(client, auth, method, path):
    r = client.request(method.upper(), path, headers=auth)
    assert r.status_code == 422, r.text


HOSTILE_NAMES = [
    "ann\x00",
    "ann\nroot",
    "ann\r",
    "a\tb",
    "\x1b[31mred",
    "ann\u202egnp.exe",
    "\u2066ann\u2069",
    "\u200b\u200b",
    "\ufeff",
    " \u200d ",
    "a" * 129,
]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_operator_names_are_printable_text(client, auth, studio, name):
    r = client.post("/api/sessions", json={"mode": "vr", "operator": name}, headers=auth)
    assert r.status_code == 422, r.text
    assert "operator" in r.json()["detail"]
    assert studio.sessions == {}


@pytest.mark.parametrize("name", ["Zoë", "李小龙", "O'Brien-Smith", "ann (night shift)"])
def test_real_names_are_kept(client, auth, name):
    r = client.post("/api/sessions", json={"mode": "vr", "operator": name}, headers=auth)
    assert r.status_code == 201 and r.json()["operator"] == name


def test_claims_reviews_and_reasons_refuse_hostile_text(client, auth, seeded):
    fault_id = seeded["fault_id"]
    for bad in ("bo\x00", "bo\u202e", "\u200b"):
        r = client.post(f"/api/faults/{fault_id}/claim", json={"operator": bad}, headers=auth)
        assert r.status_code == 422, bad
        r = client.post(f"/api/faults/{fault_id}/discard", json={"reason": bad}, headers=auth)
        assert r.status_code == 422, bad
        r = client.post("/api/demos/nope/accept", json={"note": bad}, headers=auth)
        assert r.status_code == 422, bad
    assert client.get(f"/api/faults/{fault_id}").json()["status"] == "open"


def test_the_session_cap_holds_under_parallel_creates(tmp_path):
    studio = make_studio(tmp_path / "capped", max_sessions=3)

    def create(i: int) -> str:
        try:
            return studio.create_session(mode="vr", operator=f"op{i}").id
        except Conflict:
            return "refused"

    try:
        with ThreadPoolExecutor(max_workers=12) as pool:
            results = list(pool.map(create, range(24)))
        assert len(studio.sessions) == 3
        assert results.count("refused") == 21
    finally:
        studio.close()


def test_a_failed_create_gives_its_slot_back(tmp_path):
    studio = make_studio(tmp_path / "capped", max_sessions=1)
    try:
        for _ in range(3):
            with pytest.raises(Exception, match="nope"):
                studio.create_session(mode="vr", operator="a", scene_id="nope")
        assert studio.create_session(mode="vr", operator="a").id in studio.sessions
        with pytest.raises(Conflict):
            studio.create_session(mode="vr", operator="b")
    finally:
        studio.close()

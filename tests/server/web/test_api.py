"""The REST API against a real studio: happy paths, refusals and bad inputs (docs/api.md)."""

from __future__ import annotations

import numpy as np
import pytest

from demos_store import decode

MUTATIONS = [
    ("post", "/api/sessions", {"mode": "vr", "operator": "ann"}),
    ("delete", "/api/sessions/abc", None),
    ("post", "/api/sessions/abc/teleop", {"key": "I"}),
    ("post", "/api/sessions/abc/recording", {"action": "start"}),
    ("post", "/api/demos/abc/accept", {}),
    ("post", "/api/demos/abc/reject", {}),
    ("post", "/api/faults", {"scene_id": "x"}),
    ("post", "/api/faults/abc/claim", {"operator": "ann"}),
    ("post", "/api/faults/abc/discard", {"reason": "r"}),
    ("post", "/api/train", {"method": "ref"}),
    ("post", "/api/train/job-abc/cancel", None),
    ("post", "/api/policies/v0001-ref-00000000/activate", None),
]


def _call(client, method, path, body, headers=None):
    kwargs = {"headers": headers or {}}
    if body is not None:
        kwargs["json"] = body
    if method == "delete":
        return client.request("DELETE", path, **kwargs)
    return getattr(client, method)(path, **kwargs)


@pytest.mark.parametrize(("method", "path", "body"), MUTATIONS)
def test_mutations_need_the_token(client, method, path, body):
    missing = _call(client, method, path, body)
    assert missing.status_code == 401
    assert "Bearer" in missing.json()["detail"]
    wrong = _call(client, method, path, body, {"Authorization": "Bearer nope"})
    assert wrong.status_code == 403


def test_health_counts_what_is_stored(client, seeded):
    health = client.get("/api/health").json()
    assert health["status"] == "ok"
    assert health["counts"] == {"demos": 0, "faults_open": 1, "faults_claimed": 0}
    assert health["sessions"] == 0 and health["active_policy"] is None


def test_openapi_documents_every_route(client):
    paths = client.get("/api/openapi.json").json()["paths"]
    for path in ("/api/sessions/{session_id}/teleop", "/api/faults/{fault_id}/claim", "/api/train"):
        assert path in paths
    assert client.get("/api/docs").status_code == 200


@pytest.mark.parametrize(
    "body",
    [
        {"mode": "xr", "operator": "ann"},
        {"mode": "vr"},
        {"mode": "vr", "operator": "  "},
        {"mode": "vr", "operator": "ann", "colour": "red"},
        {"mode": "vr", "operator": "ann", "seed": -1},
        {"mode": "vr", "operator": "ann", "input_device": "joystick"},
    ],
)
def test_bad_session_bodies_are_422(client, auth, body):
    r = client.post("/api/sessions", json=body, headers=auth)
    assert r.status_code == 422
    assert r.json()["detail"]


def test_not_json_is_422(client, auth):
    r = client.post(
        "/api/sessions", content=b"{nope", headers={**auth, "Content-Type": "application/json"}
    )
    assert r.status_code == 422


@pytest.mark.parametrize(
    "path",
    [
        "/api/sessions/nope",
        "/api/sessions/nope/scene",
        "/api/demos/nope",
        "/api/demos/nope/download",
        "/api/faults/nope",
        "/api/scenes/nope",
        "/api/scenes/nope/thumbnail.png",
        "/api/train/nope",
    ],
)
def test_unknown_ids_are_404(client, auth, path):
    r = client.get(path, headers=auth)
    assert r.status_code == 404
    assert "nope" in r.json()["detail"]


def test_unknown_ids_in_mutations_are_404(client, auth):
    assert client.post("/api/demos/nope/accept", json={}, headers=auth).status_code == 404
    assert (
        client.post("/api/faults/nope/claim", json={"operator": "a"}, headers=auth).status_code
        == 404
    )
    assert client.request("DELETE", "/api/sessions/nope", headers=auth).status_code == 404
    r = client.post("/api/policies/v0001-ref-00000000/activate", headers=auth)
    assert r.status_code == 404
    r = client.post("/api/faults", json={"scene_id": "nope"}, headers=auth)
    assert r.status_code == 404


def test_vr_session_record_accept_lands_in_the_store(client, auth, studio):
    created = client.post(
        "/api/sessions", json={"mode": "vr", "operator": "ann", "seed": 3}, headers=auth
    )
    assert created.status_code == 201
    session = created.json()
    sid, z0 = session["id"], session["state"]["tcp"]["position"][2]
    assert session["state"]["recording"] == "idle" and session["state"]["step"] == 0
    assert client.get("/api/sessions", headers=auth).json()[0]["id"] == sid

    def post(path, body):
        r = client.post(f"/api/sessions/{sid}/{path}", json=body, headers=auth)
        assert r.status_code == 200, r.text
        return r.json()["state"]

    assert post("recording", {"action": "start"})["recording"] == "recording"
    for _ in range(3):
        state = post("teleop", {"key": "O"})
    assert state["recorded_steps"] == 3
    assert state["tcp"]["position"][2] == pytest.approx(z0 - 0.03, abs=1e-6)
    state = post("recording", {"action": "stop"})
    assert state["recording"] == "review"
    episode_id = state["last_episode_id"]
    assert client.get(f"/api/demos/{episode_id}").json()["status"] == "pending"
    assert post("recording", {"action": "accept"})["recording"] == "idle"

    record = client.get(f"/api/demos/{episode_id}").json()
    assert record["status"] == "accepted" and record["mode"] == "vr"
    assert record["operator"] == "ann" and record["input_device"] == "keyboard"
    assert record["n_steps"] == 3 and record["scene_id"]
    blob = client.get(record["download_url"]).content
    episode = decode(blob)
    assert np.allclose(episode.actions[:, 2], -1.0)
    assert episode.observations.shape == (4, 69)
    assert studio.store.info(episode_id).status == "accepted"
    listed = client.get("/api/demos", params={"status": "accepted", "mode": "vr"}).json()
    assert [d["id"] for d in listed] == [episode_id]
    again = client.post(f"/api/demos/{episode_id}/accept", json={}, headers=auth)
    assert again.status_code == 409
    assert client.request("DELETE", f"/api/sessions/{sid}", headers=auth).status_code == 204
    assert client.get(f"/api/sessions/{sid}", headers=auth).status_code == 404


def test_recording_commands_in_the_wrong_state_are_409(client, auth):
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth).json()[
        "id"
    ]
    for action in ("stop", "accept", "discard"):
        r = client.post(f"/api/sessions/{sid}/recording", json={"action": action}, headers=auth)
        assert r.status_code == 409, action
    r = client.post(f"/api/sessions/{sid}/recording", json={"action": "pause"}, headers=auth)
    assert r.status_code == 422


def test_discarded_recording_is_rejected_with_a_note(client, auth, studio):
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth).json()[
        "id"
    ]
    client.post(f"/api/sessions/{sid}/teleop", json={"key": "R"}, headers=auth)
    client.post(f"/api/sessions/{sid}/teleop", json={"key": "I"}, headers=auth)
    state = client.post(f"/api/sessions/{sid}/teleop", json={"key": "R"}, headers=auth).json()
    episode_id = state["state"]["last_episode_id"]
    r = client.post(f"/api/sessions/{sid}/recording", json={"action": "discard"}, headers=auth)
    assert r.json()["state"]["recording"] == "idle"
    record = studio.store.info(episode_id)
    assert record.status == "rejected" and record.review_note == "discarded by operator"


@pytest.mark.parametrize(
    "body",
    [
        {"key": "W"},
        {"key": "II"},
        {"action": [2, 0, 0, 0, 0, 0]},
        {"action": [0, 0, 0]},
        {"key": "I", "action": [0, 0, 0, 0, 0, 0]},
        {},
        {"target": {"position": [0, 0], "wxyz": [1, 0, 0, 0]}},
        {"target": {"position": [0, 0, 0.1], "wxyz": [0, 0, 0, 0]}},
    ],
)
def test_bad_teleop_is_422(client, auth, body):
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth).json()[
        "id"
    ]
    r = client.post(f"/api/sessions/{sid}/teleop", json=body, headers=auth)
    assert r.status_code == 422, r.text


def test_teleop_target_is_servoed_within_the_step_limit(client, auth):
    session = client.post(
        "/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth
    ).json()
    sid, tcp = session["id"], session["state"]["tcp"]
    goal = [tcp["position"][0] + 0.05, tcp["position"][1], tcp["position"][2]]
    body = {"target": {"position": goal, "wxyz": tcp["wxyz"]}}
    state = client.post(f"/api/sessions/{sid}/teleop", json=body, headers=auth).json()["state"]
    moved = state["tcp"]["position"][0] - tcp["position"][0]
    assert 0 < moved <= 0.01 + 1e-9  # one control tick: at most max_translation
    action = {"action": [0, 0, 0, 0, 0, 0.5]}
    r = client.post(f"/api/sessions/{sid}/teleop", json=action, headers=auth)
    assert r.status_code == 200


def test_scene_geometry_and_no_cloud_in_vr(client, auth):
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth).json()[
        "id"
    ]
    geo = client.get(f"/api/sessions/{sid}/scene", headers=auth).json()
    assert len(geo["bin"]["boxes"]) == 5
    assert sum(p["target"] for p in geo["parts"]) == 1
    part = geo["parts"][0]
    assert len(part["mesh"]["vertices"]) % 3 == 0 and len(part["mesh"]["faces"]) % 3 == 0
    assert geo["gripper"]["mesh"]["faces"] and geo["cloud_url"] is None
    assert client.get(f"/api/sessions/{sid}/cloud", headers=auth).status_code == 404


def test_reset_gives_a_new_episode(client, auth):
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "a"}, headers=auth).json()[
        "id"
    ]
    state = client.post(f"/api/sessions/{sid}/reset", json={"seed": 5}, headers=auth).json()[
        "state"
    ]
    assert state["episode"] == 2 and state["step"] == 0


def test_av_session_from_a_fault_counts_its_demo(client, auth, seeded, studio):
    fault_id = seeded["fault_id"]
    fault = client.get(f"/api/faults/{fault_id}").json()
    assert fault["status"] == "open" and fault["required_demos"] == 10
    assert fault["thumbnail_url"] and fault["policy_version"] == "example-naive-descent"
    png = client.get(fault["thumbnail_url"])
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"

    claim = client.post(f"/api/faults/{fault_id}/claim", json={"operator": "bo"}, headers=auth)
    assert claim.status_code == 200
    token = claim.json()["token"]
    assert claim.json()["fault"]["claimed_by"] == "bo"
    held = client.post(f"/api/faults/{fault_id}/claim", json={"operator": "cy"}, headers=auth)
    assert held.status_code == 409 and "bo" in held.json()["detail"]

    body = {"mode": "av", "operator": "bo", "fault_id": fault_id, "claim_token": token}
    session = client.post("/api/sessions", json=body, headers=auth).json()
    sid = session["id"]
    assert session["scene_id"] == fault["scene_id"] and session["fault_id"] == fault_id
    client.post(f"/api/sessions/{sid}/recording", json={"action": "start"}, headers=auth)
    client.post(f"/api/sessions/{sid}/teleop", json={"key": "U"}, headers=auth)
    client.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}, headers=auth)
    pending = client.get(f"/api/faults/{fault_id}").json()
    assert pending["pending_demos"] == 1 and pending["accepted_demos"] == 0
    state = client.post(
        f"/api/sessions/{sid}/recording", json={"action": "accept"}, headers=auth
    ).json()["state"]
    record = client.get(f"/api/demos/{state['last_episode_id']}").json()
    assert record["mode"] == "av" and record["fault_id"] == fault_id
    counted = client.get(f"/api/faults/{fault_id}").json()
    assert counted["accepted_demos"] == 1 and counted["status"] == "claimed"
    assert [d["id"] for d in client.get("/api/demos", params={"fault_id": fault_id}).json()] == [
        record["id"]
    ]
    client.request("DELETE", f"/api/sessions/{sid}", headers=auth)
    assert client.get(f"/api/faults/{fault_id}").json()["status"] == "open"


def test_av_session_claims_for_the_operator_and_refuses_a_held_fault(client, auth, seeded):
    fault_id = seeded["fault_id"]
    body = {"mode": "av", "operator": "bo", "fault_id": fault_id}
    first = client.post("/api/sessions", json=body, headers=auth)
    assert first.status_code == 201
    assert client.get(f"/api/faults/{fault_id}").json()["claimed_by"] == "bo"
    second = client.post("/api/sessions", json={**body, "operator": "cy"}, headers=auth)
    assert second.status_code == 409
    wrong = client.post("/api/sessions", json={**body, "claim_token": "bad"}, headers=auth)
    assert wrong.status_code == 409
    assert (
        client.post("/api/sessions", json={"mode": "av", "operator": "a"}, headers=auth).status_code
        == 422
    )


def test_fault_report_release_discard(client, auth, seeded):
    fault = client.post(
        "/api/faults",
        json={"scene_id": seeded["scene_id"], "policy_version": "v1", "required_demos": 2},
        headers=auth,
    )
    assert fault.status_code == 201
    fid = fault.json()["id"]
    listed = [f["id"] for f in client.get("/api/faults", params={"status": "open"}).json()]
    assert listed == [seeded["fault_id"], fid]  # oldest first
    token = client.post(f"/api/faults/{fid}/claim", json={"operator": "a"}, headers=auth).json()[
        "token"
    ]
    assert (
        client.post(f"/api/faults/{fid}/release", json={"token": "x"}, headers=auth).status_code
        == 409
    )
    released = client.post(f"/api/faults/{fid}/release", json={"token": token}, headers=auth)
    assert released.json()["status"] == "open"
    assert (
        client.post(f"/api/faults/{fid}/discard", json={"reason": ""}, headers=auth).status_code
        == 422
    )
    discarded = client.post(
        f"/api/faults/{fid}/discard", json={"reason": "camera glare"}, headers=auth
    )
    assert discarded.json()["status"] == "discarded"
    assert discarded.json()["discard_reason"] == "camera glare"
    again = client.post(f"/api/faults/{fid}/discard", json={"reason": "x"}, headers=auth)
    assert again.status_code == 409
    assert client.get("/api/faults", params={"status": "weird"}).status_code == 422
    bad = client.post("/api/faults", json={"scene_id": "a", "required_demos": 0}, headers=auth)
    assert bad.status_code == 422


def test_scenes_upload_list_and_refusals(tmp_path, seeded):
    from fastapi.testclient import TestClient

    from server.web.app import create_app
    from tests.server.conftest import make_studio

    studio = make_studio(tmp_path / "small", max_upload_mb=0.01)
    try:
        with TestClient(create_app(studio)) as client:
            auth = {"Authorization": f"Bearer {studio.token}"}
            blob = _snapshot_bytes(studio)
            r = client.post("/api/scenes", files={"file": ("s.npz", blob)}, headers=auth)
            assert r.status_code == 201, r.text
            scene_id = r.json()["scene_id"]
            assert client.get(f"/api/scenes/{scene_id}").json()["meta"]["source"] == "upload"
            assert scene_id in [s["scene_id"] for s in client.get("/api/scenes").json()]
            big = client.post("/api/scenes", files={"file": ("c.ply", b"x" * 20000)}, headers=auth)
            assert big.status_code == 413
            bad = client.post("/api/scenes", files={"file": ("c.txt", b"x")}, headers=auth)
            assert bad.status_code == 422
            junk = client.post("/api/scenes", files={"file": ("c.npz", b"junk")}, headers=auth)
            assert junk.status_code == 422
            cloud = client.post("/api/scenes", files={"file": ("c.ply", b"ply junk")}, headers=auth)
            assert cloud.status_code == 422 and cloud.json()["detail"]
            k = client.post(
                "/api/scenes",
                files={"file": ("d.png", b"x")},
                data={"intrinsics": "1,2"},
                headers=auth,
            )
            assert k.status_code == 422
            vr = client.post(
                "/api/sessions",
                json={"mode": "vr", "operator": "a", "scene_id": scene_id},
                headers=auth,
            )
            assert vr.status_code == 201 and vr.json()["scene_id"] == scene_id
    finally:
        studio.close()


def _snapshot_bytes(studio) -> bytes:
    env = studio.make_env()
    env.reset(seed=1)
    return env.snapshot().to_bytes()


def test_json_bodies_over_the_limit_are_413(client, auth):
    r = client.post(
        "/api/sessions",
        content=b" " * (5 * 2**20),
        headers={**auth, "Content-Type": "application/json"},
    )
    assert r.status_code == 413

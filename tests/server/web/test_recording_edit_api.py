"""``/api/sessions/{id}/recording/{undo,rerecord,trim}`` through the real app, env and store."""

from __future__ import annotations

ACTION = [0.2, 0.1, 0.2, 0.0, 0.0, 0.1]


def _session(client, auth) -> str:
    body = {"mode": "vr", "operator": "ana", "input_device": "api", "seed": 3}
    r = client.post("/api/sessions", json=body, headers=auth)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _record(client, auth, sid: str, steps: int) -> dict:
    client.post(f"/api/sessions/{sid}/recording", json={"action": "start"}, headers=auth)
    for _ in range(steps):
        r = client.post(f"/api/sessions/{sid}/teleop", json={"action": ACTION}, headers=auth)
        assert r.status_code == 200, r.text
    return r.json()["state"]


def test_undo_goes_back_and_says_what_it_cannot(client, auth):
    sid = _session(client, auth)
    url = f"/api/sessions/{sid}/recording/undo"
    assert client.post(url, json={"steps": 1}, headers=auth).status_code == 409  # not recording
    after = [_record(client, auth, sid, 1)]
    for _ in range(4):
        r = client.post(f"/api/sessions/{sid}/teleop", json={"action": ACTION}, headers=auth)
        after.append(r.json()["state"])
    r = client.post(url, json={"steps": 3}, headers=auth)
    assert r.status_code == 200, r.text
    state = r.json()["state"]
    assert state["step"] == 2 and state["recorded_steps"] == 2
    assert state["tcp"] == after[1]["tcp"]
    r = client.post(url, json={"steps": 9}, headers=auth)
    assert r.status_code == 409 and "can undo 1..2 steps" in r.json()["detail"]
    assert client.post(url, json={"steps": 0}, headers=auth).status_code == 422  # the model's
    assert client.post(url, headers=auth).json()["state"]["step"] == 1  # default: one step
    assert client.post(url, json={"steps": 1}).status_code == 401


def test_trim_in_review_then_accept_stores_the_trimmed_take(client, auth, studio):
    sid = _session(client, auth)
    _record(client, auth, sid, 6)
    client.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}, headers=auth)
    url = f"/api/sessions/{sid}/recording/trim"
    r = client.post(url, json={"start": 2, "end": 9}, headers=auth)
    assert r.status_code == 409
    assert r.json()["detail"] == (
        "trim keeps steps [start, end) with 0 <= start < end <= 6 (the take has 6 steps), "
        "got start=2 end=9"
    )
    assert client.post(url, json={"start": "1", "end": 3}, headers=auth).status_code == 422
    r = client.post(url, json={"start": 1, "end": 5}, headers=auth)
    assert r.status_code == 200, r.text
    state = r.json()["state"]
    assert state["recording"] == "review" and state["recorded_steps"] == 4
    client.post(f"/api/sessions/{sid}/recording", json={"action": "accept"}, headers=auth)
    demo = client.get(f"/api/demos/{state['last_episode_id']}", headers=auth).json()
    assert demo["status"] == "accepted" and demo["n_steps"] == 4


def test_rerecord_starts_over_from_the_episode_start(client, auth):
    sid = _session(client, auth)
    url = f"/api/sessions/{sid}/recording/rerecord"
    assert client.post(url, headers=auth).status_code == 409  # nothing recorded yet
    start = client.get(f"/api/sessions/{sid}", headers=auth).json()["state"]
    _record(client, auth, sid, 3)  # start goes back to the scene's start, where the take begins
    r = client.post(url, headers=auth)
    assert r.status_code == 200
    state = r.json()["state"]
    assert state["recording"] == "recording" and state["step"] == 0
    assert state["tcp"] == start["tcp"]


def test_a_pending_demo_trims_through_the_demos_api_and_its_session_follows(client, auth):
    sid = _session(client, auth)
    _record(client, auth, sid, 5)
    client.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}, headers=auth)
    old = client.get(f"/api/sessions/{sid}", headers=auth).json()["state"]["last_episode_id"]
    url = f"/api/demos/{old}/trim"
    r = client.post(url, json={"start": 0, "end": 6}, headers=auth)
    assert r.status_code == 409 and "the take has 5 steps" in r.json()["detail"]
    r = client.post(url, json={"start": 0, "end": 3, "reviewer": "ana"}, headers=auth)
    assert r.status_code == 200, r.text
    demo = r.json()
    assert demo["id"] != old and demo["n_steps"] == 3 and demo["status"] == "pending"
    assert client.get(f"/api/demos/{old}", headers=auth).status_code == 404
    state = client.get(f"/api/sessions/{sid}", headers=auth).json()["state"]
    assert state["last_episode_id"] == demo["id"] and state["recorded_steps"] == 3
    client.post(f"/api/sessions/{sid}/recording", json={"action": "accept"}, headers=auth)
    again = client.post(f"/api/demos/{demo['id']}/trim", json={"start": 0, "end": 1}, headers=auth)
    assert again.status_code == 409 and "accepted already" in again.json()["detail"]
    assert (
        client.post("/api/demos/nope/trim", json={"start": 0, "end": 1}, headers=auth).status_code
        == 404
    )

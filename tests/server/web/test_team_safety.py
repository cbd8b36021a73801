"""Team safety over HTTP: a fault someone holds is refused to others (409 naming the holder),
unless taken over; the previous holder's session is told and stops counting its demos."""

from __future__ import annotations

import pytest

from server.core.session_events import SessionEvent
from server.web.viser_proxy import signed_in_operator

UP = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # a full-scale step up: away from the parts


@pytest.fixture
def held(client, auth, seeded):
    """ana claims the example fault and opens its AV session."""
    fid = seeded["fault_id"]
    claim = client.post(f"/api/faults/{fid}/claim", json={"operator": "ana"}, headers=auth).json()
    session = client.post(
        "/api/sessions",
        json={"mode": "av", "operator": "ana", "fault_id": fid, "claim_token": claim["token"]},
        headers=auth,
    ).json()
    return {"fault_id": fid, "token": claim["token"], "session_id": session["id"]}


def _record(client, auth, session_id: str) -> str:
    """One short recording in the session, stored as pending; its episode id."""
    client.post(f"/api/sessions/{session_id}/recording", json={"action": "start"}, headers=auth)
    for _ in range(3):
        client.post(f"/api/sessions/{session_id}/teleop", json={"action": UP}, headers=auth)
    stopped = client.post(
        f"/api/sessions/{session_id}/recording", json={"action": "stop"}, headers=auth
    )
    return stopped.json()["state"]["last_episode_id"]


def test_others_are_refused_with_409_naming_the_holder(client, auth, held):
    fid = held["fault_id"]
    refusals = [
        client.post(f"/api/faults/{fid}/claim", json={"operator": "bob"}, headers=auth),
        client.post(
            f"/api/faults/{fid}/discard", json={"reason": "glare", "operator": "bob"}, headers=auth
        ),
        client.post(f"/api/faults/{fid}/discard", json={"reason": "glare"}, headers=auth),
        client.post(f"/api/faults/{fid}/release", json={"token": "not-it"}, headers=auth),
    ]
    for r in refusals:
        assert r.status_code == 409, r.text
        assert "claimed by ana" in r.json()["detail"], r.text
    assert "takeover" in refusals[1].json()["detail"]  # the way out is named
    demo_id = _record(client, auth, held["session_id"])
    accept = client.post(f"/api/demos/{demo_id}/accept", json={"reviewer": "bob"}, headers=auth)
    assert accept.status_code == 409 and "claimed by ana" in accept.json()["detail"]
    assert client.get(f"/api/demos/{demo_id}").json()["status"] == "pending"
    assert client.get(f"/api/faults/{fid}").json()["status"] == "claimed"
    mine = client.post(f"/api/demos/{demo_id}/accept", json={"reviewer": "ana"}, headers=auth)
    assert mine.status_code == 200, mine.text


def test_takeover_tells_the_holders_session_and_its_accept_is_refused(client, auth, held, studio):
    fid, sid = held["fault_id"], held["session_id"]
    told: list[SessionEvent] = []
    studio.get_session(sid).add_listener(told.append)
    before = _record(client, auth, sid)  # recorded while ana held it: counts for the fault
    taken = client.post(f"/api/faults/{fid}/takeover", json={"operator": "bob"}, headers=auth)
    assert taken.status_code == 200, taken.text
    body = taken.json()
    assert (body["taken_from"], body["fault"]["claimed_by"]) == ("ana", "bob")
    assert [e.detail for e in told if "taken over by bob" in e.detail], told
    view = client.get(f"/api/sessions/{sid}", headers=auth).json()
    assert view["fault_taken_over_by"] == "bob"

    accept = client.post(f"/api/sessions/{sid}/recording", json={"action": "accept"}, headers=auth)
    assert accept.status_code == 409
    assert f"fault {fid} taken over by bob" in accept.json()["detail"]
    discard = client.post(
        f"/api/sessions/{sid}/recording", json={"action": "discard"}, headers=auth
    )
    assert discard.status_code == 200  # her own recording she may still throw away
    after = _record(client, auth, sid)
    demos = {d["id"] for d in client.get("/api/demos", params={"fault_id": fid}).json()}
    assert before in demos and after not in demos  # no longer attached to bob's fault

    # the old token holds nothing; bob's does
    old = client.post(f"/api/faults/{fid}/release", json={"token": held["token"]}, headers=auth)
    assert old.status_code == 409 and "claimed by bob" in old.json()["detail"]
    gone = client.post(
        f"/api/faults/{fid}/discard", json={"reason": "glare", "token": body["token"]}, headers=auth
    )
    assert gone.status_code == 200 and gone.json()["status"] == "discarded"


def test_the_holder_may_discard_and_the_session_is_told(client, auth, held, studio):
    fid, sid = held["fault_id"], held["session_id"]
    told: list[SessionEvent] = []
    studio.get_session(sid).add_listener(told.append)
    r = client.post(
        f"/api/faults/{fid}/discard", json={"reason": "glare", "operator": "ana"}, headers=auth
    )
    assert r.status_code == 200 and r.json()["status"] == "discarded"
    assert any("was discarded (glare)" in e.detail for e in told)
    closed = client.post(f"/api/faults/{fid}/takeover", json={"operator": "bob"}, headers=auth)
    assert closed.status_code == 409 and "nothing to take over" in closed.json()["detail"]


def test_my_demos_filter_and_claimed_count(client, auth, held):
    assert client.get("/api/health").json()["counts"]["faults_claimed"] == 1
    demo_id = _record(client, auth, held["session_id"])
    mine = client.get("/api/demos", params={"operator": "ana", "status": "pending"}).json()
    assert [d["id"] for d in mine] == [demo_id]
    assert client.get("/api/demos", params={"operator": "bob"}).json() == []


def test_login_names_the_operator_a_viser_tab_records_as(client, auth, studio):
    r = client.post("/api/login", json={"operator": "ana b"}, headers=auth)
    assert r.status_code == 204
    name = f"avstudio_operator_{studio.config.api_port}"
    cookie = r.cookies.get(name)
    assert cookie == "ana%20b"  # URL-quoted: cookies and header values are not free text
    assert signed_in_operator(studio, {name: cookie}) == "ana b"
    assert signed_in_operator(studio, {name: "%0Aevil"}) is None  # edited by hand: nobody
    assert signed_in_operator(studio, {}) is None
    assert client.post("/api/login", json={"operator": "a\u0000"}, headers=auth).status_code == 422
    assert client.post("/api/login", headers=auth).status_code == 204  # no body: as before

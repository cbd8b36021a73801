"""The session state's ``feedback`` through REST: typed, and the same numbers the session has."""

from __future__ import annotations

import pytest


def test_rest_state_carries_the_episode_feedback(client, auth, studio):
    created = client.post(
        "/api/sessions", json={"mode": "vr", "operator": "ann", "seed": 3}, headers=auth
    )
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    fb = created.json()["state"]["feedback"]
    assert fb["step"] == 0 and fb["max_steps"] == 200 and fb["outcome"] is None
    r = client.post(f"/api/sessions/{sid}/teleop", json={"key": "O"}, headers=auth)
    assert r.status_code == 200, r.text
    fb = r.json()["state"]["feedback"]
    assert fb["step"] == 1 and fb["robot_time_s"] == pytest.approx(0.04)
    assert fb["message"] == "" and fb["in_tolerance"] is False
    assert set(fb["clearance"]) == {"distance_m", "nearest", "warning"}
    live = studio.sessions[sid].state()["feedback"]
    assert fb["distance_m"] == pytest.approx(live["distance_m"])
    assert fb["angle_deg"] == pytest.approx(live["angle_deg"])
    schema = client.get("/api/openapi.json").json()["components"]["schemas"]
    assert "EpisodeFeedbackModel" in schema and "ClearanceModel" in schema

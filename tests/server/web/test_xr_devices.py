"""Pose messages that name their device (the desktop client's gamepad, 3D mouse, held keys)."""

from __future__ import annotations

from tests.server.web.test_xr import pose, session, until  # noqa: F401  (session: a fixture)


def test_a_gamepad_pose_stream_records_a_gamepad_episode(client, session, studio):  # noqa: F811
    url = f"/api/sessions/{session.id}/xr?token=test-token"
    with client.websocket_connect(url) as ws:
        ws.receive_json()
        ws.send_json({**pose([0, 0, 0], trigger=True), "device": "gamepad"})
        until(ws, lambda m: m.get("state", {}).get("recording") == "recording")
        ws.send_json({**pose([0, 0, 0], squeeze=True), "device": "gamepad"})
        ws.send_json({**pose([0, 0.015, 0], squeeze=True), "device": "gamepad"})  # 15 mm up
        until(ws, lambda m: m.get("state", {}).get("recorded_steps", 0) >= 2)
        ws.send_json({**pose([0, 0.015, 0]), "device": "gamepad"})
        ws.send_json({**pose([0, 0.015, 0], trigger=True), "device": "gamepad"})
        msg = until(ws, lambda m: m.get("state", {}).get("recording") == "review")
    record = studio.store.info(msg["state"]["last_episode_id"])
    assert record.input_device == "gamepad"
    episode = studio.store.get(record.id)
    assert episode.extra.get("session_id") == session.id and episode.n_steps >= 2


def test_an_unknown_device_is_an_error_and_the_socket_stays_open(client, session):  # noqa: F811
    url = f"/api/sessions/{session.id}/xr?token=test-token"
    with client.websocket_connect(url) as ws:
        ws.receive_json()
        ws.send_json({**pose([0, 0, 0]), "device": "joystick"})
        err = until(ws, lambda m: m["type"] == "error")
        assert "'device' must be one of webxr, gamepad, spacemouse, keyboard" in err["detail"]
        ws.send_json({**pose([0, 0, 0], trigger=True), "device": "spacemouse"})
        until(ws, lambda m: m.get("state", {}).get("recording") == "recording")

"""The WebXR teleop socket: clutch motion moves the TCP, the trigger records webxr episodes."""

from __future__ import annotations

import pytest
from starlette.websockets import WebSocketDisconnect

IDENTITY = [0.0, 0.0, 0.0, 1.0]


def pose(position, squeeze=False, trigger=False, t=0.0, xyzw=IDENTITY):
    return {
        "type": "pose",
        "t": t,
        "position": list(position),
        "xyzw": list(xyzw),
        "squeeze": squeeze,
        "trigger": trigger,
    }


def until(ws, predicate, limit=200):
    for _ in range(limit):
        msg = ws.receive_json()
        if predicate(msg):
            return msg
    raise AssertionError("no matching message")


@pytest.fixture
def session(studio):
    return studio.create_session(mode="vr", operator="xr-op", input_device="webxr")


def test_bad_token_and_unknown_session_close_with_codes(client, session):
    url = f"/api/sessions/{session.id}/xr?token=nope"
    with pytest.raises(WebSocketDisconnect) as bad, client.websocket_connect(url) as ws:
        ws.receive_json()
    assert bad.value.code == 4403
    url = "/api/sessions/nope/xr?token=test-token"
    with pytest.raises(WebSocketDisconnect) as missing, client.websocket_connect(url) as ws:
        ws.receive_json()
    assert missing.value.code == 4404


def test_squeeze_held_motion_moves_the_tcp(client, session):
    start = session.state()["tcp"]["position"]
    with client.websocket_connect(f"/api/sessions/{session.id}/xr?token=test-token") as ws:
        assert ws.receive_json()["type"] == "state"
        ws.send_json(pose([0.1, 1.2, -0.3]))  # not squeezed: nothing moves
        ws.send_json(pose([0.12, 1.2, -0.3]))
        ws.send_json(pose([0.1, 1.2, -0.3], squeeze=True, t=1.0))  # clutch engages here
        ws.send_json(pose([0.125, 1.21, -0.3], squeeze=True, t=2.0))  # +25 mm x, +10 mm up
        msg = until(
            ws,
            lambda m: (
                m["type"] == "state"
                and abs(m["state"]["tcp"]["position"][0] - (start[0] + 0.025)) < 1e-4
            ),
        )
        assert msg["t"] == 2.0  # the newest pose the step applied
        tcp = msg["state"]["tcp"]["position"]
        assert tcp[2] == pytest.approx(start[2] + 0.01, abs=1e-4)  # XR y is world z
        assert tcp[1] == pytest.approx(start[1], abs=1e-4)
        ws.send_json(pose([0.125, 1.21, -0.35], squeeze=True, t=3.0))  # XR -z: world +y
        msg = until(
            ws,
            lambda m: (
                m["type"] == "state"
                and abs(m["state"]["tcp"]["position"][1] - (start[1] + 0.05)) < 1e-4
            ),
        )
        steps = msg["state"]["step"]
        assert 3 <= steps <= 10  # within the 10 mm per step limit, no more ticks than needed


def test_trigger_records_a_webxr_episode(client, session, studio):
    with client.websocket_connect(f"/api/sessions/{session.id}/xr?token=test-token") as ws:
        ws.receive_json()
        ws.send_json(pose([0, 1, 0], trigger=True))
        until(ws, lambda m: m.get("state", {}).get("recording") == "recording")
        ws.send_json(pose([0, 1, 0], squeeze=True))
        ws.send_json(pose([0, 0.98, 0], squeeze=True))  # 20 mm down
        until(ws, lambda m: m.get("state", {}).get("recorded_steps", 0) >= 2)
        ws.send_json(pose([0, 0.98, 0], squeeze=False))
        ws.send_json(pose([0, 0.98, 0], trigger=True))
        msg = until(ws, lambda m: m.get("state", {}).get("recording") == "review")
    episode_id = msg["state"]["last_episode_id"]
    record = studio.store.info(episode_id)
    assert record.input_device == "webxr" and record.status == "pending"
    assert record.n_steps >= 2 and record.mode == "vr"


def test_bad_messages_get_an_error_and_the_socket_stays_open(client, session):
    with client.websocket_connect(f"/api/sessions/{session.id}/xr?token=test-token") as ws:
        ws.receive_json()
        for bad in (
            "not json",
            "[1, 2]",
            '{"type": "wave"}',
            '{"type": "pose", "position": [0, 0], "xyzw": [0, 0, 0, 1]}',
            '{"type": "pose", "position": [0, 0, 0], "xyzw": [0, 0, 0, 0], "squeeze": true}',
            '{"type": "pose", "position": [0, 0, 0], "xyzw": [0, 0, 0, 1], "squeeze": "yes"}',
        ):
            ws.send_text(bad)
            msg = until(ws, lambda m: m["type"] == "error")
            assert msg["detail"]
        ws.send_json(pose([0, 1, 0], squeeze=True))
        ws.send_json(pose([0.01, 1, 0], squeeze=True))
        assert until(ws, lambda m: m["type"] == "state" and m["state"]["step"] == 1)


def _hostile_messages() -> list[str | bytes]:
    deep = "[" * 30_000 + "]" * 30_000
    huge_int = "1" * 400
    return [
        b"\x00\x01binary",
        f'{{"type": "pose", "position": [{huge_int}, 0, 0], "xyzw": [0, 0, 0, 1]}}',
        deep,
        '{"type": "pose", "position": ' + deep + "}",
        "{" * 10 + '"',
        "x" * 100_000,
        '{"type": "pose", "position": [1e308, 0, 0], "xyzw": [0, 0, 0, 1], "squeeze": true}',
        '{"type": "pose", "position": [-1e308, 0, 0], "xyzw": [0, 0, 0, 1], "squeeze": true}',
        '{"type": "pose", "position": [0, 0, 0], "xyzw": [1e308, 1e308, 0, 1], "squeeze": true}',
        '{"type": "pose", "position": [NaN, 0, 0], "xyzw": [0, 0, 0, 1], "squeeze": true}',
        '{"type": "pose", "position": [0, 0, 0], "xyzw": [0, 0, 0, 1], "t": Infinity}',
    ]


def test_hostile_frames_get_an_error_and_the_session_keeps_stepping(client, session, caplog):
    """Binary, a 400-digit integer, 30,000-deep nesting, ±1e308 squeeze poses: an error each."""
    with client.websocket_connect(f"/api/sessions/{session.id}/xr?token=test-token") as ws:
        ws.receive_json()
        ws.send_json(pose([0, 1, 0], squeeze=True))  # a clutch anchored at a sane pose first
        for bad in _hostile_messages():
            if isinstance(bad, bytes):
                ws.send_bytes(bad)
            else:
                ws.send_text(bad)
            msg = until(ws, lambda m: m["type"] == "error")
            assert msg["detail"] and "\n" not in msg["detail"]
        ws.send_json(pose([0, 1, 0], squeeze=False))
        ws.send_json(pose([0, 1, 0], squeeze=True))
        ws.send_json(pose([0.01, 1, 0], squeeze=True))
        state = until(ws, lambda m: m["type"] == "state" and m["state"]["step"] >= 1)["state"]
    assert all(abs(v) < 1.0 for v in state["tcp"]["position"])
    assert "control tick failed" not in caplog.text

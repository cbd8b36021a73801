"""Human takeover: the policy drives a session, the operator takes over and hands back; the
recorded episode labels robot 0, pre-intervention −10, intervention 1. Hand-off: every step's
TCP pose reaches a Zenoh subscriber as PoseStamped CDR (decoded with pycdr2)."""

from __future__ import annotations

import json
import queue
import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from demos_store.bus import BusConfig, free_endpoint, open_session
from server.core.handoff import TcpTargetPublisher
from server.core.takeover import PRE_WINDOW
from server.web.app import create_app
from tests.demos_store.conftest import wait_routed
from tests.polling import scaled
from tests.server.conftest import make_studio
from tests.server.core.test_handoff import PoseStamped
from tests.server.tiny_policy import add_policy

RATE_HZ = 100.0  # the control loop 4× faster than the studio's 25 Hz: the same code, less wait
SEED = 11  # a scene where the barely trained policy wanders for a while (no early collision)


class Steps:
    """Counts a session's steps by source; `wait(n, source)` blocks until n more arrived."""

    def __init__(self, session) -> None:
        self.cv = threading.Condition()
        self.by_source: dict[str, int] = {}
        self.events: list[dict] = []
        session.add_listener(self._on)

    def _on(self, event) -> None:
        with self.cv:
            self.events.append(event)
            if event.kind == "step":
                self.by_source[event.source] = self.by_source.get(event.source, 0) + 1
            self.cv.notify_all()

    def count(self, source: str) -> int:
        with self.cv:
            return self.by_source.get(source, 0)

    def wait(self, n: int, source: str, timeout: float = 20.0) -> None:
        goal = self.count(source) + n
        with self.cv:
            assert self.cv.wait_for(lambda: self.by_source.get(source, 0) >= goal, scaled(timeout))


@pytest.fixture
def rig(tmp_path):
    studio = make_studio(tmp_path / "data", rate_hz=RATE_HZ)
    with TestClient(create_app(studio)) as client:
        yield studio, client, {"Authorization": f"Bearer {studio.token}"}
    studio.close()


def test_autopilot_needs_an_active_policy(rig):
    _, client, auth = rig
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "o"}, headers=auth)
    sid = sid.json()["id"]
    response = client.post(f"/api/sessions/{sid}/autopilot", json={"on": True}, headers=auth)
    assert response.status_code == 409 and "activate a policy first" in response.json()["detail"]
    assert client.get(f"/api/sessions/{sid}/autopilot", headers=auth).json()["on"] is False
    assert client.post(f"/api/sessions/{sid}/autopilot", json={}, headers=auth).status_code == 422
    assert (
        client.post("/api/sessions/nope/autopilot", json={"on": True}, headers=auth).status_code
        == 404
    )


def test_takeover_and_hand_back_label_the_recorded_episode(rig):
    studio, client, auth = rig
    version = add_policy(studio)
    body = {"mode": "vr", "operator": "ana", "seed": SEED}
    sid = client.post("/api/sessions", json=body, headers=auth).json()["id"]
    session = studio.get_session(sid)
    steps = Steps(session)
    assert client.post(f"/api/sessions/{sid}/recording", json={"action": "start"}, headers=auth)

    pilot = client.post(f"/api/sessions/{sid}/autopilot", json={"on": True}, headers=auth)
    assert pilot.status_code == 200, pilot.text
    assert pilot.json() == {
        "on": True,
        "driver": "policy",
        "policy_version": version,
        "pre_window": PRE_WINDOW,
        "takeovers": 0,
        "handbacks": 0,
    }
    steps.wait(25, "policy")  # the policy drives at the control rate, nobody touching anything

    # any teleop input takes over at once: the key is applied, the policy stops
    state = client.post(f"/api/sessions/{sid}/teleop", json={"key": "I"}, headers=auth).json()
    assert state["state"]["autopilot"]["driver"] == "operator"  # the answer says who drives
    policy_before = steps.count("policy")
    for key in ("J", "K"):
        client.post(f"/api/sessions/{sid}/teleop", json={"key": key}, headers=auth)
    session.submit_action([0, 0, 0.2, 0, 0, 0], "api").result(scaled(5))
    assert steps.count("policy") == policy_before  # the policy did not step meanwhile
    assert client.get(f"/api/sessions/{sid}/autopilot", headers=auth).json()["takeovers"] == 1

    back = client.post(f"/api/sessions/{sid}/autopilot", json={"on": True}, headers=auth).json()
    assert back["driver"] == "policy" and back["handbacks"] == 1  # hand back
    steps.wait(5, "policy")
    off = client.post(f"/api/sessions/{sid}/autopilot", json={"on": False}, headers=auth)
    assert off.json()["on"] is False
    client.post(f"/api/sessions/{sid}/teleop", json={"key": "L"}, headers=auth)  # a demo step
    stopped = client.post(f"/api/sessions/{sid}/recording", json={"action": "stop"}, headers=auth)
    episode = studio.store.get(stopped.json()["state"]["last_episode_id"])

    labels, sources = episode.labels.tolist(), episode.extra["step_sources"]
    assert not episode.terminations.any() and not episode.truncations.any()  # still going
    first_operator = sources.index("keyboard")
    assert first_operator >= 25 and set(sources[:first_operator]) == {"policy"}
    assert labels[: first_operator - PRE_WINDOW] == [0] * (first_operator - PRE_WINDOW)
    assert labels[first_operator - PRE_WINDOW : first_operator] == [-10] * PRE_WINDOW
    assert labels[first_operator : first_operator + 4] == [1, 1, 1, 1]  # I, J, K, the action
    assert sources[first_operator : first_operator + 4] == ["keyboard"] * 3 + ["api"]
    handed = first_operator + 4
    policy_after = sources[handed:].index("keyboard")
    assert policy_after >= 5 and set(sources[handed : handed + policy_after]) == {"policy"}
    assert labels[handed : handed + policy_after] == [0] * policy_after  # robot again
    assert labels[-1] == -1 and sources[-1] == "keyboard"  # autopilot off: a demo step
    assert episode.mode == "vr" and episode.input_device == "keyboard"
    assert episode.policy_version == version
    assert episode.extra["takeovers"] == [{"step": first_operator, "relabelled": PRE_WINDOW}]


def test_a_reset_gives_the_wheel_back_and_hand_back_needs_an_autopilot(rig):
    studio, client, auth = rig
    add_policy(studio)
    sid = client.post("/api/sessions", json={"mode": "vr", "operator": "o"}, headers=auth).json()
    session = studio.get_session(sid["id"])
    session.engage_autopilot(studio.policies.load())
    session.submit_key("U").result(scaled(5))
    assert session.autopilot_state()["driver"] == "operator"
    session.reset(SEED)
    assert session.autopilot_state()["driver"] == "policy"
    session.disengage_autopilot()
    with pytest.raises(Exception, match="switch the autopilot on first"):
        session.hand_back()


def test_every_session_step_is_handed_off_as_pose_stamped(tmp_path):
    endpoint = free_endpoint()
    bus = open_session(BusConfig(listen=[endpoint]))
    robot = open_session(BusConfig(connect=[endpoint]))
    received: queue.Queue = queue.Queue()
    sub = robot.declare_subscriber("cell/robot/tcp_target", lambda s: received.put(s))
    studio = make_studio(tmp_path / "data", rate_hz=RATE_HZ)
    try:
        studio.attach_bus(bus, "avstudio")
        studio.handoff = TcpTargetPublisher(bus, "cell/robot/tcp_target", frame_id="base_link")
        assert wait_routed(bus, "cell/robot/tcp_target")
        add_policy(studio)
        session = studio.create_session(mode="vr", operator="o", seed=SEED)
        steps = Steps(session)
        session.engage_autopilot(studio.policies.load())
        steps.wait(3, "policy")
        state = session.submit_key("I").result(scaled(5))  # takeover: the operator's target now
        got = []
        while len(got) < 4 or json.loads(got[-1].attachment.to_bytes())["source"] != "operator":
            got.append(received.get(timeout=scaled(10)))
        sources = [json.loads(s.attachment.to_bytes())["source"] for s in got]
        assert sources[:3] == ["policy"] * 3 and sources[-1] == "operator"
        message = PoseStamped.deserialize(got[-1].payload.to_bytes())
        assert message.header.frame_id == "base_link"
        position = message.pose.position
        assert [position.x, position.y, position.z] == pytest.approx(
            state["tcp"]["position"], abs=1e-9
        )
        q = message.pose.orientation
        wxyz = np.array([q.w, q.x, q.y, q.z]) * np.sign(q.w or 1.0)
        expected = np.array(state["tcp"]["wxyz"]) * np.sign(state["tcp"]["wxyz"][0] or 1.0)
        assert np.allclose(wxyz, expected, atol=1e-6)
    finally:
        sub.undeclare()
        studio.close()
        robot.close()
        bus.close()


def test_serve_wires_the_hand_off_key_only_with_a_bus(tmp_path):
    from server.serve import _attach_handoff

    studio = make_studio(tmp_path / "data")
    bus = open_session(BusConfig(listen=[free_endpoint()]))
    try:
        _attach_handoff(studio, "cell/robot/tcp_target", "base_link")
        assert studio.handoff is None  # no bus: a warning, no hand-off
        studio.attach_bus(bus, "avstudio")
        _attach_handoff(studio, "cell/robot/tcp_target", "base_link")
        assert studio.handoff.key == "cell/robot/tcp_target"
        assert studio.handoff.frame_id == "base_link"
        session = studio.create_session(mode="vr", operator="o")
        session.submit_key("I").result(scaled(5))
        assert studio.handoff.published == 1
    finally:
        studio.close()
        bus.close()


def test_the_viser_tab_lets_the_policy_drive_takes_over_on_a_key_and_hands_back(tmp_path):
    from viser import _messages as m

    from server.viser.app import ViserFrontend
    from server.viser.protocol import ViserProtocolClient

    studio = make_studio(tmp_path / "data", rate_hz=RATE_HZ)
    front = ViserFrontend(studio, host="127.0.0.1", port=0)
    client = None
    try:
        add_policy(studio)
        session = studio.create_session(mode="vr", operator="o", seed=SEED)
        steps = Steps(session)
        client = ViserProtocolClient(
            front.port,
            search=f"?session={session.id}",
            headers=front.relay_headers,
            timeout=scaled(30),
        )
        box = client.wait_for(
            lambda x: x["type"] == "GuiCheckboxMessage" and x["props"]["label"] == "Policy drives"
        )
        client.send(m.GuiUpdateMessage(uuid=box["uuid"], updates={"value": True}))
        steps.wait(3, "policy")
        assert session.autopilot_state()["driver"] == "policy"
        client.press("I")  # a key takes over
        steps.wait(1, "keyboard")
        assert session.autopilot_state()["driver"] == "operator"
        client.click("Hand back")
        steps.wait(3, "policy")
        assert session.autopilot_state()["handbacks"] == 1
        client.send(m.GuiUpdateMessage(uuid=box["uuid"], updates={"value": False}))
        with steps.cv:
            assert steps.cv.wait_for(lambda: session.autopilot is None, scaled(10))
    finally:
        if client is not None:
            client.close()
        studio.viser = None
        front.stop()
        studio.close()

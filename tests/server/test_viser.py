"""viser operator tabs through a protocol-level client: binding, scene, hotkeys, buttons."""

from __future__ import annotations

import math
import time

import pytest

from server.viser_app import ViserFrontend
from server.viser_protocol import ViserProtocolClient


@pytest.fixture
def frontend(studio):
    front = ViserFrontend(studio, host="127.0.0.1", port=0)
    yield front
    studio.viser = None
    front.stop()


def _wait(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise TimeoutError("condition not met")


def test_tab_binds_to_its_session_and_hotkeys_step_the_env(studio, frontend):
    session = studio.create_session(mode="vr", operator="ann", input_device="keyboard")
    client = ViserProtocolClient(frontend.port, search=f"?session={session.id}")
    try:
        part = client.wait_for(
            lambda x: x["type"] == "MeshMessage" and x["name"].startswith("/scene/parts/")
        )
        assert part["props"]["vertices"].size > 0
        client.wait_for(lambda x: x["type"] == "TransformControlsMessage")
        client.wait_for(lambda x: x["name"] == "/scene/grasp_area" if "name" in x else False)
        z0 = session.state()["tcp"]["position"][2]
        mark = client.mark()
        client.press("O")  # down
        _wait(lambda: session.state()["step"] == 1)
        assert session.state()["tcp"]["position"][2] == pytest.approx(z0 - 0.01, abs=1e-6)
        # the TCP frame moved in this tab's scene
        moved = client.wait_for(
            lambda x: x["type"] == "SetPositionMessage" and x["name"] == "/scene/tcp", start=mark
        )
        assert moved["position"][2] == pytest.approx(z0 - 0.01, abs=1e-5)
        assert len(studio.sessions) == 1  # the tab did not make a session of its own
    finally:
        client.close()


def test_buttons_record_a_keyboard_demo_into_the_store(studio, frontend):
    session = studio.create_session(mode="vr", operator="ann")
    client = ViserProtocolClient(frontend.port, search=f"?session={session.id}")
    try:
        client.click("Start recording")
        _wait(lambda: session.recording == "recording")
        for key in ("I", "I", "N"):
            client.press(key)
        _wait(lambda: session.state()["recorded_steps"] == 3)
        client.press("R")  # stop
        _wait(lambda: session.recording == "review")
        episode_id = session.state()["last_episode_id"]
        client.click("Accept")
        _wait(lambda: studio.store.info(episode_id).status == "accepted")
        record = studio.store.info(episode_id)
        assert record.n_steps == 3 and record.input_device == "keyboard"
        client.wait_for(lambda x: x["type"] == "NotificationShowMessage")
    finally:
        client.close()


def test_tab_without_a_session_gets_its_own_vr_session(studio, frontend):
    client = ViserProtocolClient(frontend.port, search="")
    try:
        _wait(lambda: len(studio.sessions) == 1)
        (session,) = studio.sessions.values()
        assert session.mode == "vr" and session.operator.startswith("viser-")
        client.wait_for(lambda x: x["type"] == "RegisterCommandMessage")
        # the tab opens framed on the bin (about half a metre away), not viser's 5 m default
        eye = client.wait_for(lambda x: x["type"] == "SetCameraPositionMessage")["position"]
        target = client.wait_for(lambda x: x["type"] == "SetCameraLookAtMessage")["look_at"]
        assert 0.3 < math.dist(eye, target) < 1.0
        assert max(abs(v) for v in target) < 0.1
    finally:
        client.close()
    _wait(lambda: len(studio.sessions) == 0)  # closed with its tab


def test_av_tab_shows_the_cloud_and_estimates(studio, frontend):
    import numpy as np

    env = studio.make_env()
    env.reset(seed=2)
    snap = env.snapshot()
    snap.arrays["points"] = np.random.default_rng(0).uniform(-0.1, 0.1, (500, 3)).astype("f4")
    snap.meta["estimates"] = [
        {
            "class": "shifting_rod",
            "confidence": 0.87,
            "position": [0, 0, 0.02],
            "wxyz": [1, 0, 0, 0],
        }
    ]
    scene_id = studio.store.put_scene(snap.to_bytes(), {"source": "test"})
    session = studio.create_session(mode="av", operator="bo", scene_id=scene_id)
    client = ViserProtocolClient(frontend.port, search=f"?session={session.id}")
    try:
        cloud = client.wait_for(lambda x: x["type"] == "PointCloudMessage")
        points = cloud["props"]["points"]
        assert points.dtype == np.float32 and points.size == 1500
        label = client.wait_for(lambda x: x["type"] == "LabelMessage")
        assert "0.87" in label["props"]["text"]
    finally:
        client.close()


def test_gizmo_drag_servos_the_tcp(studio, frontend):
    from viser import _messages as m

    session = studio.create_session(mode="vr", operator="ann")
    client = ViserProtocolClient(frontend.port, search=f"?session={session.id}")
    try:
        gizmo = client.wait_for(lambda x: x["type"] == "TransformControlsMessage")
        tcp = session.state()["tcp"]
        goal = (tcp["position"][0], tcp["position"][1] + 0.025, tcp["position"][2])
        client.send(
            m.TransformControlsUpdateMessage(
                name="/scene/target",
                wxyz=tuple(tcp["wxyz"]),
                position=goal,
                owner=gizmo.get("owner", ""),
            )
        )
        _wait(lambda: session.state()["step"] == 3)  # 25 mm at 10 mm a step
        assert session.state()["tcp"]["position"][1] == pytest.approx(goal[1], abs=1e-4)
        time.sleep(0.15)  # reached: idle ticks do not step
        assert session.state()["step"] == 3
    finally:
        client.close()

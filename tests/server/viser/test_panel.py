"""The operator panel through viser's protocol: binding, feedback, countdown, buttons, camera.

A real studio and viser behind the real relay (`test_viser`'s ``frontend``); the panel's state is
read back from the messages a page receives (each widget's last props, by uuid). The countdown
runs on a `ManualScheduler` the test moves, so nothing sleeps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from viser import _messages as m

from server.core.countdown import ManualScheduler
from server.viser.protocol import ViserProtocolClient
from server.viser.scene import AREA_COLOUR, GRIPPER_COLOUR, SUCCESS_COLOUR, TARGET_COLOUR
from tests.polling import scaled, wait_for
from tests.server.viser.test_viser import frontend  # noqa: F401  (the fixture)
from twin.demonstrator import ScriptedDemonstrator

BUTTONS = {
    "start": "Start recording",
    "stop": "Stop recording",
    "accept": "Accept",
    "discard": "Discard",
    "new_scene": "New scene",
}


def widgets(client: ViserProtocolClient) -> dict[str, dict[str, Any]]:
    """Every GUI widget's props as the page has them now (creation, then updates), by uuid."""
    out: dict[str, dict[str, Any]] = {}
    with client._cond:
        messages = list(client.messages)
    for msg in messages:
        if msg["type"].startswith("Gui") and "props" in msg and "uuid" in msg:
            out[msg["uuid"]] = {**msg["props"], "type": msg["type"], "value": msg.get("value")}
        elif msg["type"] == "GuiUpdateMessage" and msg["uuid"] in out:
            out[msg["uuid"]].update(msg["updates"])
    return out


def markdowns(client: ViserProtocolClient) -> list[str]:
    return [w["_markdown"] for w in widgets(client).values() if w["type"] == "GuiMarkdownMessage"]


def wait_markdown(client: ViserProtocolClient, pred: Callable[[str], bool], what: str) -> str:
    return wait_for(lambda: next((t for t in markdowns(client) if pred(t)), None), 30, 0.02, what)


def enabled(client: ViserProtocolClient) -> dict[str, bool]:
    """The panel's buttons that are enabled ({} until they all arrived)."""
    by_label = {w["label"]: w for w in widgets(client).values() if w["type"] == "GuiButtonMessage"}
    if not set(BUTTONS.values()) <= set(by_label):
        return {}
    return {key: not by_label[label]["disabled"] for key, label in BUTTONS.items()}


def wait_enabled(client: ViserProtocolClient, *on: str) -> None:
    want = {key: key in on for key in BUTTONS}
    wait_for(lambda: enabled(client) == want, 30, 0.02, f"only {on} enabled")


def widget_uuid(client: ViserProtocolClient, kind: str, label: str) -> str:
    msg = client.wait_for(lambda x: x["type"] == kind and x["props"].get("label") == label)
    return msg["uuid"]


def set_value(client: ViserProtocolClient, kind: str, label: str, value: Any) -> None:
    client.send(m.GuiUpdateMessage(uuid=widget_uuid(client, kind, label), updates={"value": value}))


def tab_of(frontend, session):  # noqa: F811
    """The session's tab once it is built (its handlers all registered: safe to click)."""
    return wait_for(
        lambda: next((v for v in frontend.front.views_of(session.id)), None),
        30, 0.02, "the tab built",
    )  # fmt: skip


@pytest.fixture
def clock(frontend) -> ManualScheduler:  # noqa: F811
    frontend.front.scheduler = clock = ManualScheduler()
    return clock


def test_the_panel_names_the_full_fault_its_scene_and_the_operator(studio, frontend):  # noqa: F811
    env = studio.make_env()
    env.reset(seed=2)
    scene_id = studio.store.put_scene(env.snapshot().to_bytes(), {"source": "test"})
    fault_id = "fault-inference-0000-long-enough-to-be-cut-" + "7" * 20
    studio.store.faults.report(scene_id=scene_id, fault_id=fault_id)
    session = studio.create_session(mode="av", operator="ana", fault_id=fault_id)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        text = wait_markdown(client, lambda t: t.startswith("**AV**"), "the binding line")
        assert f"session `{session.id}`" in text and f"fault `{fault_id}`" in text
        assert f"scene `{session.scene_id}`" in text and "operator **ana**" in text
        client.wait_for(
            lambda x: x["type"] == "GuiFolderMessage" and x["props"]["label"] == "AV view"
        )
        kinds = {x["type"] for x in client.messages}
        assert "NotificationShowMessage" not in kinds  # bound as asked: no fallback warning
    finally:
        client.close()


def test_feedback_and_buttons_follow_the_episode(studio, frontend, clock):  # noqa: F811
    session = studio.create_session(mode="vr", operator="ann", seed=1)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        wait_enabled(client, "start", "new_scene")
        client.press("O")
        wait_for(lambda: session.state()["step"] == 1, 30, 0.02, "one step")
        text = wait_markdown(client, lambda t: t.startswith("steps **1 / 200**"), "the budget")
        fb = session.state()["feedback"]
        assert f"{1000 * fb['distance_m']:.1f} mm" in text and f"{fb['angle_deg']:.1f}°" in text
        assert "clearance" in text
        bar = next(w for w in widgets(client).values() if w["type"] == "GuiProgressBarMessage")
        assert bar["value"] == pytest.approx(0.5)  # 1 of 200 steps

        client.click("Start recording")  # the countdown: nothing recorded yet, Stop cancels
        wait_markdown(client, lambda t: "Recording starts in 3" in t, "the countdown at 3")
        wait_enabled(client, "stop")
        assert session.recording == "idle"
        clock.advance(1.0)
        wait_markdown(client, lambda t: "Recording starts in 2" in t, "the countdown at 2")
        clock.advance(2.0)
        wait_for(lambda: session.recording == "recording", 30, 0.02, "the recording")
        wait_for(
            lambda: not any("Recording starts" in t for t in markdowns(client)),
            30, 0.02, "the countdown line gone",
        )  # fmt: skip
        wait_enabled(client, "stop")
        client.press("I")
        wait_for(lambda: session.state()["recorded_steps"] == 1, 30, 0.02, "a recorded step")
        client.click("Stop recording")
        wait_enabled(client, "accept", "discard")
        client.click("Discard")
        wait_enabled(client, "start", "new_scene")

        client.press("R")  # R counts down too, and R again cancels
        wait_markdown(client, lambda t: "Recording starts in 3" in t, "the R countdown")
        client.press("R")
        wait_enabled(client, "start", "new_scene")
        clock.advance(5.0)
        assert session.recording == "idle" and clock.pending == 0
    finally:
        client.close()


def test_the_key_step_slider_scales_the_keys(studio, frontend):  # noqa: F811
    session = studio.create_session(mode="vr", operator="ann", seed=1)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        view = tab_of(frontend, session)
        z0 = session.state()["tcp"]["position"][2]
        set_value(client, "GuiSliderMessage", "Key step", 0.25)
        wait_for(lambda: view.panel.key_scale.value == 0.25, 30, 0.02, "the slider's value")
        client.press("O")
        wait_for(lambda: session.state()["step"] == 1, 30, 0.02, "one step")
        assert session.state()["tcp"]["position"][2] == pytest.approx(z0 - 0.0025, abs=1e-6)
    finally:
        client.close()


def _drive_to_success(session) -> dict[str, Any]:
    """The scripted demonstrator through the session's own input queue (the panel sees a
    session, whoever drives it)."""
    demo = ScriptedDemonstrator(session.env, seed=0)
    demo.reset()
    state = session.state()
    for _ in range(200):
        state = session.submit_action(demo.act(session.observation), "api").result(scaled(10))
        if state["done"]:
            break
    return state


def test_success_is_the_panel_state_lights_the_scene_and_keys_say_they_are_ignored(
    studio,
    frontend,  # noqa: F811
):
    session = studio.create_session(mode="vr", operator="ann", seed=0)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        gripper = client.wait_for(lambda x: x["name"] == "/scene/tcp/gripper" if "name" in x else 0)
        assert tuple(gripper["props"]["color"]) == GRIPPER_COLOUR != TARGET_COLOUR
        target = next(p for p in session.scene_geometry()["parts"] if p["target"])
        target_name = f"/scene/parts/{target['slot']}"
        state = _drive_to_success(session)
        assert state["success"], state["feedback"]
        line = wait_markdown(client, lambda t: t.startswith("### ✅ Success"), "the success line")
        assert f"in {state['step']} steps" in line and "New scene" in line
        for name in ("/scene/grasp_area", target_name):
            client.wait_for(
                lambda x, n=name: (
                    x["type"] == "SceneNodeUpdateMessage"
                    and x["name"] == n
                    and tuple(x["updates"].get("color", ())) == SUCCESS_COLOUR
                )
            )
        wait_enabled(client, "start", "new_scene")
        notes_before = sum(x["type"] == "NotificationShowMessage" for x in client.messages)
        client.press("I")
        note = client.wait_for(
            lambda x: (
                x["type"] == "NotificationShowMessage" and "keys are ignored" in x["props"]["title"]
            )
        )
        assert "Success" in note["props"]["body"]
        client.press("I")  # said once an episode, not a toast a key
        mark = client.mark()
        client.click("New scene")
        wait_for(lambda: session.state()["episode"] == 2, 30, 0.02, "a new episode")
        area = client.wait_for(  # redrawn for the new episode, in its own colour again
            lambda x: x.get("name") == "/scene/grasp_area" and x["type"] == "BoxMessage",
            start=mark,
        )
        assert tuple(area["props"]["color"]) == AREA_COLOUR
        notes = sum(x["type"] == "NotificationShowMessage" for x in client.messages)
        assert notes == notes_before + 1
        assert session.state()["step"] == 0  # the ignored keys stepped nothing
        wait_for(lambda: not any(t.startswith("### ") for t in markdowns(client)), 30, 0.02)
    finally:
        client.close()


def test_out_of_steps_is_said_in_the_panel(tmp_path):
    from tests.server.conftest import make_studio

    studio = make_studio(tmp_path / "data", env_options={"pool_size": 2, "max_steps": 2})
    try:
        session = studio.create_session(mode="vr", operator="ann", seed=1)
        for _ in range(2):
            session.submit_key("U").result(scaled(10))
        fb = session.state()["feedback"]
        from server.viser.panel import budget_colour, feedback_markdown, state_line

        assert state_line(session.state(), None).startswith("### ⏱ Out of steps (2/2)")
        assert budget_colour(fb) == "red" and feedback_markdown(fb).startswith("steps **2 / 2**")
        assert state_line(session.state(), 2) == "### ⏺ Recording starts in 2…"
    finally:
        studio.close()


def test_camera_presets_and_follow_tcp(studio, frontend):  # noqa: F811
    from server.viser.camera import FOLLOW_OFFSET, PRESETS

    session = studio.create_session(mode="vr", operator="ann", seed=1)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        eye, look = PRESETS["Side"]
        set_value(client, "GuiButtonGroupMessage", "View", "Side")
        client.wait_for(
            lambda x: x["type"] == "SetCameraPositionMessage" and np.allclose(x["position"], eye)
        )
        client.wait_for(
            lambda x: x["type"] == "SetCameraLookAtMessage" and np.allclose(x["look_at"], look)
        )
        set_value(client, "GuiCheckboxMessage", "Follow TCP", True)
        mark = client.mark()
        client.press("I")
        wait_for(lambda: session.state()["step"] == 1, 30, 0.02, "one step")
        tcp = np.asarray(session.state()["tcp"]["position"])
        client.wait_for(
            lambda x: x["type"] == "SetCameraLookAtMessage" and np.allclose(x["look_at"], tcp),
            start=mark,
        )
        assert math.dist(tcp + FOLLOW_OFFSET, tcp) > 0.3  # behind and above, not in the gripper
    finally:
        client.close()


def test_av_view_controls_the_cloud_estimates_and_parts(studio, frontend):  # noqa: F811
    env = studio.make_env()
    env.reset(seed=2)
    snap = env.snapshot()
    snap.arrays["points"] = np.random.default_rng(0).uniform(-0.1, 0.1, (800, 3)).astype("f4")
    snap.meta["estimates"] = [
        {"class": "rod", "confidence": c, "position": [0.01 * i, 0, 0.02], "wxyz": [1, 0, 0, 0]}
        for i, c in enumerate((0.35, 0.9))
    ]
    scene_id = studio.store.put_scene(snap.to_bytes(), {"source": "test"})
    session = studio.create_session(mode="av", operator="bo", scene_id=scene_id)
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        cloud = client.wait_for(lambda x: x["type"] == "PointCloudMessage")
        assert cloud["props"]["colors"].size == 800 * 3  # coloured by height: per point
        mark = client.mark()
        set_value(client, "GuiSliderMessage", "Cloud opacity", 0.5)
        splats = client.wait_for(lambda x: x["type"] == "BatchedMeshesMessage", start=mark)
        assert splats["name"] == "/scene/cloud" and splats["props"]["opacity"] == 0.5
        assert splats["props"]["batched_positions"].size == 800 * 3
        mark = client.mark()
        set_value(client, "GuiSliderMessage", "Cloud opacity", 1.0)
        set_value(client, "GuiSliderMessage", "Point size (mm)", 5.0)
        client.wait_for(
            lambda x: x["type"] == "PointCloudMessage" and x["props"]["point_size"] == 0.005,
            start=mark,
        )
        mark = client.mark()
        set_value(client, "GuiSliderMessage", "Min confidence", 0.5)  # hides the 0.35 one
        hidden = client.wait_for(
            lambda x: x["type"] == "SetSceneNodeVisibilityMessage" and not x["visible"],
            start=mark,
        )
        assert hidden["name"] == "/scene/estimates/0"
        mark = client.mark()
        set_value(client, "GuiCheckboxMessage", "Twin parts", False)
        client.wait_for(
            lambda x: (
                x["type"] == "SetSceneNodeVisibilityMessage"
                and x["name"].startswith("/scene/parts/")
                and not x["visible"]
            ),
            start=mark,
        )
        mark = client.mark()
        set_value(client, "GuiCheckboxMessage", "Point cloud", False)
        client.wait_for(
            lambda x: x["type"] == "RemoveSceneNodeMessage" and x["name"] == "/scene/cloud",
            start=mark,
        )
    finally:
        client.close()


def test_a_vr_tab_has_no_av_view(studio, frontend):  # noqa: F811
    session = studio.create_session(mode="vr", operator="ann")
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        client.wait_for(lambda x: x["type"] == "RegisterCommandMessage")
        folders = {x["props"]["label"] for x in client.messages if x["type"] == "GuiFolderMessage"}
        assert "AV view" not in folders and "Camera" in folders
    finally:
        client.close()


def test_a_closed_session_says_so_in_the_panel_and_offers_nothing(studio, frontend):  # noqa: F811
    session = studio.create_session(mode="vr", operator="ann")
    client = frontend.tab(search=f"?session={session.id}")
    try:
        tab_of(frontend, session)
        wait_enabled(client, "start", "new_scene")
        studio.close_session(session.id)
        line = wait_markdown(client, lambda t: "was closed" in t, "the closed line")
        assert session.id in line and "studio page" in line
        wait_enabled(client)
    finally:
        client.close()

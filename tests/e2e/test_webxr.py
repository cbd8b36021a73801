"""The WebXR client with iwer's emulated Quest 3 in headless Chromium drives the server's env."""

from __future__ import annotations

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.pages import open_studio, session_of

pytestmark = pytest.mark.e2e


def right(page: Page, script: str) -> None:
    """Run `script` with `r` = iwer's emulated right controller."""
    page.evaluate(f"() => {{ const r = window.avstudioXR.device.controllers.right; {script} }}")


def move(page: Page, dx: float, dy: float, dz: float) -> None:
    right(page, f"r.position.set(r.position.x + {dx}, r.position.y + {dy}, r.position.z + {dz});")


def frames(page: Page, n: int = 3) -> None:
    """Wait until the client has streamed `n` more pose messages."""
    sent = page.evaluate("window.avstudioXR.posesSent")
    page.wait_for_function(f"window.avstudioXR.posesSent >= {sent + n}")


def test_emulated_controller_moves_the_tcp_and_records_a_webxr_episode(studio, context):
    start = open_studio(context, studio)
    start.get_by_label("emulated headset").check()
    with context.expect_page() as opened:
        start.get_by_role("button", name="Open the WebXR client").click()
    page = opened.value
    sid = session_of(page.url)
    assert "emulate=1" in page.url
    assert studio.session(sid)["input_device"] == "webxr"
    page.wait_for_function("window.avstudioXR && window.avstudioXR.ready")
    scene = page.evaluate("window.avstudioXR.scene")
    assert scene["parts"] > 0 and scene["targets"] == 1 and scene["boxes"] > 0

    page.get_by_role("button", name="Enter VR").click()
    page.wait_for_function("window.avstudioXR.presenting && window.avstudioXR.posesSent > 3")
    x0, y0, z0 = studio.session(sid)["state"]["tcp"]["position"]

    # Squeeze (the clutch), then move the controller 6 cm right and 4 cm up in XR space:
    # the TCP follows to world +x and +z (XR y is world z).
    right(page, "r.updateButtonValue('squeeze', 1);")
    frames(page)
    move(page, 0.06, 0.04, 0.0)
    _, y, _ = studio.wait_for(
        "the TCP to follow the controller",
        lambda: (
            (p := studio.session(sid)["state"]["tcp"]["position"])[0] > x0 + 0.055
            and p[2] > z0 + 0.035
            and p
        ),
    )
    assert abs(y - y0) < 0.01
    expect(page.locator("#hud")).to_contain_text("step")

    # Trigger: start recording (the episode restarts in the same scene); squeeze and move 3 cm
    # away from the operator (XR -z is world +y); trigger again: stop.
    right(page, "r.updateButtonValue('squeeze', 0);")
    frames(page)
    right(page, "r.updateButtonValue('trigger', 1);")
    studio.wait_for("recording", lambda: studio.session(sid)["state"]["recording"] == "recording")
    right(page, "r.updateButtonValue('trigger', 0);")
    right(page, "r.updateButtonValue('squeeze', 1);")
    frames(page)
    move(page, 0.0, 0.0, -0.03)
    studio.wait_for("recorded steps", lambda: studio.session(sid)["state"]["recorded_steps"] >= 3)
    right(page, "r.updateButtonValue('squeeze', 0);")
    frames(page)
    right(page, "r.updateButtonValue('trigger', 1);")
    state = studio.wait_for(
        "review", lambda: (s := studio.session(sid)["state"])["recording"] == "review" and s
    )
    right(page, "r.updateButtonValue('trigger', 0);")
    expect(page.locator("#hud")).to_contain_text("recording: review")

    demo_id = state["last_episode_id"]
    demo = studio.get(f"/api/demos/{demo_id}")
    assert (demo["input_device"], demo["status"], demo["mode"]) == ("webxr", "pending", "vr")
    assert demo["n_steps"] == state["recorded_steps"] >= 3
    assert demo_id in [d["id"] for d in studio.get("/api/demos?input_device=webxr")]
    with studio.store() as store:
        assert store.info(demo_id).input_device == "webxr"
        episode = store.get(demo_id)
        assert len(episode.actions) == demo["n_steps"]
        assert episode.actions[:, 1].max() > 0.0  # the +y motion is in the recorded actions
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)

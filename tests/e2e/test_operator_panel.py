"""The viser operator panel in headless Chromium: mid-episode feedback, then success.

A VR session opened from the start page as an operator would; its scene is reset to a seed
whose key route to the grasp is known (`tests/e2e/driving.py`), and every key is pressed in
viser, one press a step. Mid-route the panel shows the step budget, the distance and angle to
the grasp and which buttons apply; at the grasp it shows the success line, and a key pressed
after it says that it is ignored. R counts 3-2-1 before the recording starts.
"""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.driving import seeded_key_plan
from tests.e2e.pages import open_vr_session, wait_for_viser
from tests.e2e.studio import Studio
from twin.env import BinPickingEnv

pytestmark = pytest.mark.e2e


def press(studio: Studio, page: Page, session_id: str, keys: list[str]) -> dict:
    """Each key once the session applied the one before (Playwright sends no auto-repeat)."""
    state = studio.session(session_id)["state"]
    for key in keys:
        before = state["step"]
        page.keyboard.press(key)
        state = studio.wait_for(
            f"key {key} applied",
            lambda b=before: (s := studio.session(session_id)["state"])["step"] > b and s,
        )
    return state


def button(page: Page, name: str):
    return page.get_by_role("button", name=name, exact=True)


def test_the_panel_mid_episode_and_after_success(studio, context):
    viser, sid = open_vr_session(context, studio)
    wait_for_viser(viser)
    seed, keys = seeded_key_plan(BinPickingEnv)
    studio.post(f"/api/sessions/{sid}/reset", {"seed": seed})
    body = viser.locator("body")
    expect(body).to_contain_text(re.compile(rf"VR\s+session\s+{sid}"))

    half = len(keys) // 2
    state = press(studio, viser, sid, keys[:half])
    fb = state["feedback"]
    expect(body).to_contain_text(f"steps {half} / {fb['max_steps']}")
    expect(body).to_contain_text(f"to grasp: {1000 * fb['distance_m']:.1f} mm")
    expect(body).to_contain_text("clearance:")
    expect(button(viser, "Start recording")).to_be_enabled()
    expect(button(viser, "New scene")).to_be_enabled()
    for name in ("Stop recording", "Accept", "Discard"):
        expect(button(viser, name)).to_be_disabled()

    state = press(studio, viser, sid, keys[half:])
    assert state["success"] and state["feedback"]["outcome"] == "success", state
    expect(body).to_contain_text(f"Success: grasp reached in {len(keys)} steps")
    viser.keyboard.press(keys[0])  # the episode is over: said, not applied
    expect(viser.get_by_text("Episode over: keys are ignored")).to_be_visible()
    assert studio.session(sid)["state"]["step"] == len(keys)

    viser.keyboard.press("R")  # the countdown, then a recording from the scene's start
    expect(body).to_contain_text(re.compile(r"Recording starts in [321]"))
    expect(button(viser, "Start recording")).to_be_disabled()
    studio.wait_for("recording", lambda: studio.session(sid)["state"]["recording"] == "recording")
    expect(body).not_to_contain_text("Recording starts in")
    assert studio.session(sid)["state"]["step"] == 0
    expect(button(viser, "Stop recording")).to_be_enabled()
    press(studio, viser, sid, keys[:1])
    button(viser, "Stop recording").click()
    studio.wait_for("review", lambda: studio.session(sid)["state"]["recording"] == "review")
    expect(button(viser, "Accept")).to_be_enabled()
    button(viser, "Discard").click()
    studio.wait_for("discarded", lambda: studio.session(sid)["state"]["recording"] == "idle")
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)

"""A user opens the studio, opens a VR session in viser, records a keyboard demo and accepts it."""

from __future__ import annotations

import pytest

from tests.e2e.pages import open_vr_session, wait_for_viser

pytestmark = pytest.mark.e2e

# One full-scale step a press (docs/api.md keymap): up, +x, +y, yaw; none heads into the bin.
KEYS = "UUUIIJJNN"


def test_keyboard_demo_recorded_in_viser_is_accepted_into_the_store(studio, context):
    viser, session_id = open_vr_session(context, studio)
    wait_for_viser(viser)
    assert studio.session(session_id)["mode"] == "vr"

    viser.keyboard.press("R")
    studio.wait_for(
        "recording", lambda: studio.session(session_id)["state"]["recording"] == "recording"
    )
    # Playwright sends no auto-repeat: a held key is one key-down, so press each step.
    for key in KEYS:
        viser.keyboard.press(key)
    state = studio.wait_for(
        f"{len(KEYS)} recorded steps",
        lambda: (s := studio.session(session_id)["state"])["recorded_steps"] >= len(KEYS) and s,
    )
    assert state["recording"] == "recording", state

    viser.get_by_role("button", name="Stop recording").click()
    state = studio.wait_for(
        "review", lambda: (s := studio.session(session_id)["state"])["recording"] == "review" and s
    )
    demo_id = state["last_episode_id"]
    assert demo_id
    assert studio.get(f"/api/demos/{demo_id}")["status"] == "pending"  # stored at once

    viser.get_by_role("button", name="Accept").click()
    demo = studio.wait_for(
        "the demo accepted",
        lambda: (d := studio.get(f"/api/demos/{demo_id}"))["status"] == "accepted" and d,
    )
    assert demo["mode"] == "vr"
    assert demo["input_device"] == "keyboard"
    assert demo["n_steps"] == len(KEYS)
    assert demo_id in [d["id"] for d in studio.get("/api/demos?status=accepted")]

    with studio.store() as store:
        record = store.info(demo_id)
        assert record.status == "accepted"
        assert record.input_device == "keyboard"
        episode = store.get(demo_id)
        assert len(episode.actions) == len(KEYS)
        # Recorded actions are env actions: one full-scale axis a key press.
        assert (abs(episode.actions).max(axis=1) == 1.0).all()
    studio.call("DELETE", f"/api/sessions/{session_id}", expect=204)

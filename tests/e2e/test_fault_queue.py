"""The fault queue: claim the example fault, record a demo in its AV session, accept it."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import expect

from tests.e2e.pages import open_studio, session_of, wait_for_viser

pytestmark = pytest.mark.e2e

UP = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # a full-scale step up: away from the parts


def test_claim_record_and_accept_counts_for_the_fault(studio, context):
    open_faults = studio.get("/api/faults?status=open")
    assert open_faults, "a fresh studio has an example fault in the queue"
    fault = open_faults[0]
    fault_id, before = fault["id"], fault["accepted_demos"]

    queue = open_studio(context, studio, "/queue.html")
    row = queue.locator(f'tr[data-fault="{fault_id}"]')
    expect(row.locator("td.accepted")).to_have_text(f"{before} / {fault['required_demos']}")
    expect(row.locator("img.thumb")).to_have_js_property("complete", True)
    assert row.locator("img.thumb").evaluate("img => img.naturalWidth") > 0, "thumbnail loads"

    with context.expect_page() as opened:
        row.get_by_role("button", name="Claim").click()
    viser = opened.value
    session_id = session_of(viser.url)
    wait_for_viser(viser)
    session = studio.session(session_id)
    assert (session["mode"], session["fault_id"]) == ("av", fault_id)
    expect(row.locator(".badge")).to_have_text("claimed")
    detail = queue.locator(f'tr[data-detail-of="{fault_id}"]')
    expect(detail.locator(f'[data-session="{session_id}"]')).to_be_visible()

    # The demonstration itself through the REST teleop route (the keyboard test covers viser).
    studio.post(f"/api/sessions/{session_id}/recording", {"action": "start"})
    for _ in range(4):
        studio.post(f"/api/sessions/{session_id}/teleop", {"action": UP})
    state = studio.post(f"/api/sessions/{session_id}/recording", {"action": "stop"})["state"]
    demo_id = state["last_episode_id"]
    assert state["recording"] == "review" and demo_id

    demo_row = detail.locator(f'tr[data-demo="{demo_id}"]')  # shows up on the next refresh
    expect(demo_row.locator(".badge")).to_have_text("pending")
    expect(row.locator("td.pending")).to_have_text("1")
    demo_row.get_by_role("button", name="Accept").click()
    expect(demo_row.locator(".badge")).to_have_text("accepted")
    expect(row.locator("td.accepted")).to_have_text(f"{before + 1} / {fault['required_demos']}")

    assert studio.get(f"/api/faults/{fault_id}")["accepted_demos"] == before + 1
    with studio.store() as store:
        record = store.info(demo_id)
        assert (record.status, record.mode, record.fault_id) == ("accepted", "av", fault_id)

    # Closing the AV session gives the fault back to the queue.
    studio.call("DELETE", f"/api/sessions/{session_id}", expect=204)
    assert studio.get(f"/api/faults/{fault_id}")["status"] == "open"


def test_refusals_show_the_servers_detail_in_a_toast(studio, context):
    fault_id = studio.get("/api/faults?status=open")[0]["id"]
    queue = context.new_page()
    queue.goto(f"{studio.base_url}/queue.html")  # no #token: this browser is not logged in
    queue.locator(f'tr[data-fault="{fault_id}"]').get_by_role("button", name="Claim").click()
    toast = queue.locator(".toast.error")
    expect(toast).to_contain_text("Claiming the fault failed")
    refused = httpx.post(f"{studio.base_url}/api/faults/{fault_id}/claim", json={"operator": "x"})
    assert refused.status_code == 401
    expect(toast).to_contain_text(refused.json()["detail"])  # the server's own words
    expect(toast).to_contain_text("enter the studio token on the start page")
    assert studio.get(f"/api/faults/{fault_id}")["status"] == "open"

"""Team safety in two browsers: ana claims, bob's queue refuses Discard and offers Take over,
ana is told; a discard asks first; a tab opened straight at viser records under the signed-in
operator, and its pending demo is on "My demos"."""

from __future__ import annotations

import pytest
from playwright.sync_api import BrowserContext, Page, expect

from tests.e2e.pages import open_studio, session_of, wait_for_viser
from tests.e2e.studio import Studio
from tests.polling import scaled

pytestmark = pytest.mark.e2e

UP = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


def as_operator(context: BrowserContext, name: str) -> BrowserContext:
    """Every page of this browser profile signs in as `name` (the start page's operator box)."""
    context.add_init_script(f"window.localStorage.setItem('avstudio.operator', {name!r})")
    return context


def new_fault(studio: Studio) -> str:
    """A fault of this test's own on the example fault's scene (the studio is shared)."""
    scene_id = studio.get("/api/faults")[0]["scene_id"]
    return studio.call("POST", "/api/faults", {"scene_id": scene_id, "required_demos": 2})["id"]


def queue_row(page: Page, fault_id: str):
    return page.locator(f'tr[data-fault="{fault_id}"]')


@pytest.fixture
def second_context(browser):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.set_default_timeout(int(scaled(30) * 1000))
    yield ctx
    ctx.close()


def test_bob_cannot_discard_anas_fault_takes_it_over_and_ana_is_told(
    studio, context, second_context
):
    fault_id = new_fault(studio)
    ana = open_studio(as_operator(context, "ana"), studio, "/queue.html")
    with context.expect_page() as opened:
        queue_row(ana, fault_id).get_by_role("button", name="Claim").click()
    ana_viser = opened.value
    ana_session = session_of(ana_viser.url)
    wait_for_viser(ana_viser)
    # her tab stays open: her session closes with it (close_with_tab, after the grace period)
    assert studio.get(f"/api/faults/{fault_id}")["claimed_by"] == "ana"

    bob = open_studio(as_operator(second_context, "bob"), studio, "/queue.html")
    row = queue_row(bob, fault_id)
    expect(row.locator(".badge")).to_have_text("claimed")
    discard = row.get_by_role("button", name="Discard…")
    expect(discard).to_be_disabled()
    expect(discard).to_have_attribute(
        "title", "ana holds this fault: only they may discard it (or take it over first)"
    )
    expect(row.locator("td.fault-id .id")).to_have_text(fault_id)  # the full id
    row.get_by_role("button", name="Take over").click()
    confirm = bob.locator(f'tr[data-confirm-of="{fault_id}"][data-confirm="takeover"]')
    expect(confirm.locator(".question")).to_contain_text(f"Take fault {fault_id} over from ana?")
    assert studio.get(f"/api/faults/{fault_id}")["claimed_by"] == "ana"  # nothing sent yet
    with second_context.expect_page() as opened:
        confirm.get_by_role("button", name="Yes, take over").click()
    bob_viser = opened.value
    bob_session = session_of(bob_viser.url)
    # software WebGL on a loaded machine: not two viser pages at once (binding a tab is
    # tests/e2e/test_fault_queue.py's); his session lives the grace period without it
    bob_viser.close()
    assert studio.get(f"/api/faults/{fault_id}")["claimed_by"] == "bob"
    assert studio.session(bob_session)["fault_id"] == fault_id

    # ana is told: her queue's toast and session line, her session's state
    expect(ana.locator(".toast.error")).to_contain_text(f"bob took fault {fault_id} over")
    assert studio.session(ana_session)["fault_taken_over_by"] == "bob"
    expect(ana.locator(f'tr[data-detail-of="{fault_id}"] .taken-over')).to_contain_text(
        "taken over by bob"
    )
    # and her session stops counting its demos for bob's fault: its accept answers 409
    studio.post(f"/api/sessions/{ana_session}/recording", {"action": "start"})
    studio.post(f"/api/sessions/{ana_session}/teleop", {"action": UP})
    studio.post(f"/api/sessions/{ana_session}/recording", {"action": "stop"})
    refused = studio.client.post(
        f"/api/sessions/{ana_session}/recording", json={"action": "accept"}
    )
    assert refused.status_code == 409, refused.text
    assert f"fault {fault_id} taken over by bob" in refused.json()["detail"]
    assert studio.get(f"/api/demos?fault_id={fault_id}") == []

    for sid in (ana_session, bob_session):
        studio.call("DELETE", f"/api/sessions/{sid}", expect=204)
    studio.post(f"/api/faults/{fault_id}/discard", {"reason": "e2e team safety"})


def test_discard_asks_first_and_the_refresh_keeps_the_buttons(studio, context):
    fault_id = new_fault(studio)
    queue = open_studio(as_operator(context, "ana"), studio, "/queue.html")
    row = queue_row(queue, fault_id)
    claim = row.get_by_role("button", name="Claim")
    claim.evaluate("b => { b.avstudioMark = true; }")  # on the element itself, not its copy
    loaded = queue.evaluate("document.body.dataset.loaded")
    queue.wait_for_function(f"document.body.dataset.loaded !== '{loaded}'")  # a refresh (3 s)
    assert claim.evaluate("b => b.avstudioMark === true"), "the refresh redrew the button"

    row.get_by_role("button", name="Discard…").click()
    form = queue.locator(f'tr[data-discard-of="{fault_id}"]')
    form.locator("input").fill("sensor glitch")
    form.get_by_role("button", name="Discard fault").click()
    confirm = queue.locator(f'tr[data-confirm-of="{fault_id}"][data-confirm="discard"]')
    expect(confirm.locator(".question")).to_contain_text(
        f"Discard fault {fault_id} (“sensor glitch”)?"
    )
    assert studio.get(f"/api/faults/{fault_id}")["status"] == "open"  # asked, not sent
    confirm.get_by_role("button", name="Yes, discard").click()
    expect(queue.locator(".toast.ok")).to_contain_text(f"Fault {fault_id} discarded")
    fault = studio.get(f"/api/faults/{fault_id}")
    assert (fault["status"], fault["discard_reason"]) == ("discarded", "sensor glitch")


def test_a_viser_tab_of_its_own_records_as_the_operator_and_my_demos_lists_it(studio, context):
    as_operator(context, "cleo")
    start = open_studio(context, studio)  # signs in: the viser cookie and the operator
    expect(start.locator("#status")).to_have_text("ok")
    viser = context.new_page()
    viser.goto(f"{studio.base_url}/viser/")  # straight at viser: a VR session of its own
    wait_for_viser(viser)
    session = studio.wait_for(
        "cleo's viser session",
        lambda: next((s for s in studio.get("/api/sessions") if s["operator"] == "cleo"), None),
    )
    studio.post(f"/api/sessions/{session['id']}/recording", {"action": "start"})
    for _ in range(3):
        studio.post(f"/api/sessions/{session['id']}/teleop", {"action": UP})
    viser.close()  # mid-recording: the studio keeps it as pending
    demo = studio.wait_for(
        "the pending demo",
        lambda: next(iter(studio.get("/api/demos?operator=cleo&status=pending")), None),
    )
    assert (demo["mode"], demo["n_steps"]) == ("vr", 3)

    mine = start
    mine.goto(f"{studio.base_url}/demos.html")
    expect(mine.locator("#operator-name")).to_have_text("cleo")
    first = mine.locator("#demos tbody tr").first
    expect(first).to_have_attribute("data-demo", demo["id"])
    expect(first.locator(".badge")).to_have_text("pending")
    expect(first.locator("td").nth(2)).to_have_text("VR")
    first.get_by_role("button", name="Accept").click()
    expect(first.locator(".badge")).to_have_text("accepted")
    assert studio.get(f"/api/demos/{demo['id']}")["status"] == "accepted"

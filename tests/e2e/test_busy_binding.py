"""Binding under a busy machine: a viser tab shows the session it was opened for, never another.

Issue 16's first defect: with the machine busy, the tab that **Claim** opened said "VR session
… · scene random" instead of the fault's AV scene, and a reload did the same. Here two
CPU-bound processes (`tests.load.cpu_hogs`: `while True: pass`, killed when the block ends)
run beside the studio and Chromium on the 2 cores while the pages open a VR session, claim a
fault and open a second tab on each session: each tab's panel must name its own session's
full id (and the fault's), and the studio must hold no session that no page asked for.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import Page, expect

from tests.e2e.pages import open_studio, session_of, wait_for_viser
from tests.e2e.studio import Studio, start_studio, stop_studio
from tests.load import cpu_hogs

pytestmark = pytest.mark.e2e
FALLBACK = "NOT THE SESSION YOU OPENED"  # server/viser/app.py's banner for a wrong binding
# A session opened for a tab closes when no tab has come for --tab-grace-s (60 s) since it was
# made; on a machine far busier than two hogs (a whole suite beside them) a tab took longer
# than that to connect and fell back, loudly. This test is about binding, not that clock.
TAB_GRACE_S = "900"


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    s = start_studio(tmp_path_factory.mktemp("busy"), extra=("--tab-grace-s", TAB_GRACE_S))
    try:
        yield s
    finally:
        stop_studio(s)


def shows_only(page: Page, session: dict, others: list[str]) -> None:
    """The tab's panel names ``session`` (mode, full id, fault) and no other session."""
    body = page.locator("body")
    where = rf"fault\s+{re.escape(session['fault_id'])}\b" if session.get("fault_id") else "scene"
    binding = rf"{session['mode'].upper()}\s+session\s+{session['id']}\s+{where}"
    expect(body).to_contain_text(re.compile(binding))  # the full session and fault ids
    expect(body).to_contain_text(re.compile(rf"operator\s+{re.escape(session['operator'])}"))
    expect(body).not_to_contain_text(FALLBACK)
    for other in others:  # (expect retries: a software-rendering tab may answer late)
        expect(body).not_to_contain_text(other)


def test_viser_tabs_show_their_own_session_beside_two_cpu_hogs(studio, context):
    fault = studio.get("/api/faults?status=open")[0]
    before = {s["id"] for s in studio.get("/api/sessions")}
    opened: list[str] = []
    with cpu_hogs(2) as hogs:
        assert all(p.poll() is None for p in hogs)
        try:
            start = open_studio(context, studio)
            expect(start.locator("#status")).to_have_text("ok")
            with context.expect_page() as vr_page:
                start.get_by_role("button", name="Open a VR session in viser").click()
            vr_tab = vr_page.value
            vr_id = session_of(vr_tab.url)
            opened.append(vr_id)

            queue = open_studio(context, studio, "/queue.html")
            row = queue.locator(f'tr[data-fault="{fault["id"]}"]')
            with context.expect_page() as av_page:
                row.get_by_role("button", name="Claim").click()
            av_tab = av_page.value
            av_id = session_of(av_tab.url)
            opened.append(av_id)

            vr, av = studio.session(vr_id), studio.session(av_id)
            assert (vr["mode"], av["mode"], av["fault_id"]) == ("vr", "av", fault["id"])
            for tab in (vr_tab, av_tab):
                wait_for_viser(tab)
            shows_only(vr_tab, vr, [av_id])
            shows_only(av_tab, av, [vr_id])

            # A second tab per session from the start page's Live sessions ("viser"): the
            # same binding path as a reload, without racing the tab-close grace period
            # (a reload that takes longer than --tab-grace-s finds its session closed).
            start.reload()
            for session, other in ((vr, av_id), (av, vr_id)):
                row = start.locator(f'tr[data-session="{session["id"]}"]')
                with context.expect_page() as again:
                    row.get_by_role("button", name="viser", exact=True).click()
                tab = again.value
                assert session_of(tab.url) == session["id"]
                wait_for_viser(tab)
                shows_only(tab, session, [other])
                tab.close()
            assert all(p.poll() is None for p in hogs), "the hogs ran throughout"

            now = {s["id"] for s in studio.get("/api/sessions")}
            assert now - before == {vr_id, av_id}, "no tab made a session of its own"
        finally:
            for sid in opened:
                studio.client.delete(f"/api/sessions/{sid}")  # gone already is fine
    assert studio.get(f"/api/faults/{fault['id']}")["status"] == "open"

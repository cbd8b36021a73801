"""The operator stats page in headless Chromium, on a studio of its own with a known history.

The studio starts on a data directory that already holds the effort history of
`tests.demos_store.effort_store` and two policy versions with inference episodes
(`tests.server.effort_fixture`), so every figure on the page is known. A demo recorded live
through the REST teleop route then shows up, timed by the recorder's clock, on Refresh.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import expect

from tests.demos_store.effort_store import build_history
from tests.e2e.pages import open_studio
from tests.e2e.studio import Studio, start_studio, stop_studio
from tests.server.effort_fixture import add_versions

pytestmark = pytest.mark.e2e

UP = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    """Overrides the package's shared studio for this module: figures need a known store."""
    tmp = tmp_path_factory.mktemp("operators")
    add_versions(build_history(tmp / "data"))
    s = start_studio(tmp)
    try:
        yield s
    finally:
        stop_studio(s)


def test_operators_page_shows_effort_and_gain(studio: Studio, context) -> None:
    page = open_studio(context, studio, "/")
    page.get_by_role("link", name="Operators", exact=True).click()
    expect(page).to_have_title("AV Studio · operators")

    bob = page.locator('#operators tr[data-operator="bob"]')
    expect(bob.locator("td")).to_have_text(
        [
            "bob",
            "2",
            "2",
            "0",
            "0",
            "30 s",
            "1 · 2 min 00 s",
            "2 min 00 s",
            "1",
            "2 min 00 s",
            "60.0",
        ]
    )
    cat = page.locator('#operators tr[data-operator="cat"] td')
    expect(cat.nth(6)).to_have_text("1 · 50 s")  # a claim released without a clearance
    expect(page.locator("#totals")).to_contain_text("3 operators · 6 demos")

    ref = page.locator('#versions tr[data-version="v0002-ref-effort02"] td')
    expect(ref).to_have_text(
        ["v0002-ref-effort02", "3", "2 min 30 s", "2 · 2 min 00 s", "50 % of 10",
         "v0001-rl_il-effort01", "+30.0 pp", "+720.0 pp/h", "+900.0 pp/h"]
    )  # fmt: skip
    first = page.locator('#versions tr[data-version="v0001-rl_il-effort01"] td')
    expect(first.nth(6)).to_have_text("–")  # nothing earlier to gain over

    page.locator('#operators tr[data-operator="ana"]').get_by_role("button").click()
    expect(page.locator("#detail-name")).to_have_text("ana")
    expect(page.locator("#episodes tbody tr")).to_have_count(3)
    expect(page.locator('#episodes tr[data-episode="ana-one"] td').nth(5)).to_have_attribute(
        "title", "steps × control period"
    )

    # A demo recorded now, through a real session: timed by the recorder, shown on Refresh.
    session = studio.post("/api/sessions", {"mode": "vr", "operator": "dan"})
    sid = session["id"]
    studio.post(f"/api/sessions/{sid}/recording", {"action": "start"})
    for _ in range(3):
        studio.post(f"/api/sessions/{sid}/teleop", {"action": UP})
    demo = studio.post(f"/api/sessions/{sid}/recording", {"action": "stop"})["state"]
    studio.post(f"/api/demos/{demo['last_episode_id']}/accept", {"reviewer": "dan"})
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)
    page.get_by_role("button", name="Refresh").click()
    dan = page.locator('#operators tr[data-operator="dan"] td')
    expect(dan.nth(1)).to_have_text("1")
    expect(dan.nth(2)).to_have_text("1")
    expect(dan.nth(5)).to_have_attribute("title", "timed: 1 by recorder's clock")
    body = studio.get("/api/operators/dan")
    assert body["episodes"][0]["timing"] == "recording" and body["episodes"][0]["teleop_s"] > 0

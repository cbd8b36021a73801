"""Small helpers the browser tests share: opening pages as a user would, reading session ids."""

from __future__ import annotations

from urllib.parse import parse_qs, urlparse

from playwright.sync_api import BrowserContext, Page, expect

from tests.e2e.studio import Studio
from tests.polling import scaled


def open_studio(context: BrowserContext, studio: Studio, path: str = "/") -> Page:
    """Open a studio page with the login link `avstudio serve` prints (`#token=...`)."""
    page = context.new_page()
    page.goto(f"{studio.base_url}{path}#token={studio.token}")
    return page


def session_of(url: str) -> str:
    """The `?session=ID` of a viser or WebXR page URL."""
    ids = parse_qs(urlparse(url).query).get("session")
    assert ids, f"no ?session= in {url}"
    return ids[0]


def wait_for_viser(page: Page) -> None:
    """Wait until viser's GUI panel is live (connected and bound to its studio session)."""
    expect(page.get_by_role("button", name="Start recording")).to_be_visible(
        timeout=scaled(60) * 1000
    )


def open_vr_session(context: BrowserContext, studio: Studio) -> tuple[Page, str]:
    """From the start page, open a VR session in viser as an operator does: its tab and id
    (the tab is not waited for: `wait_for_viser`)."""
    start = open_studio(context, studio)
    expect(start.locator("#status")).to_have_text("ok")
    with context.expect_page() as opened:
        start.get_by_role("button", name="Open a VR session in viser").click()
    return opened.value, session_of(opened.value.url)

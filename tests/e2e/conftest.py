"""Browser end-to-end fixtures: one real studio process and Debian's headless Chromium.

Playwright drives `/usr/bin/chromium` (never a downloaded browser) with the flags that work on
these machines (docs: /work/shared/STACK.md). Without that binary every test here is skipped.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.studio import REPO, Studio, start_studio, stop_studio
from tests.polling import scaled

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TIMEOUT_MS = int(scaled(30) * 1000)  # every page action and expect() (AVSTUDIO_TEST_TIMEOUT_SCALE)
VENDOR = REPO / "webui" / "node_modules"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    if CHROMIUM.exists():
        return
    skip = pytest.mark.skip(
        reason=f"{CHROMIUM} is missing (make install puts Debian's chromium there)"
    )
    for item in items:
        if "e2e" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="package")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    for module in ("three/build/three.module.js", "iwer/build/iwer.module.js"):
        if not (VENDOR / module).is_file():
            pytest.fail(f"{VENDOR / module} is missing: run `make install` (npm ci --prefix webui)")
    s = start_studio(tmp_path_factory.mktemp("studio"))
    try:
        yield s
    finally:
        stop_studio(s)


@pytest.fixture(scope="package")  # ended with tests/e2e: one sync_playwright runs at a time,
def browser() -> Iterator:  # and tests elsewhere (tests/security) start their own
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=TIMEOUT_MS)  # expect()'s own default is 5 s
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def context(browser, studio: Studio) -> Iterator:
    """A fresh browser profile per test; uncaught errors in our pages fail the test."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []

    def on_error(err) -> None:
        if err.page is None or err.page.url.startswith(studio.base_url):
            errors.append(f"{err.page.url if err.page else '?'}: {err.error}")

    ctx.on("weberror", on_error)
    yield ctx
    ctx.close()
    assert not errors, f"uncaught errors in the studio's pages: {errors}\n{studio.log_tail()}"

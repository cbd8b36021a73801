"""The docs' screenshots, taken from a real studio by a script anyone can rerun.

    make screenshots                  # or: .venv/bin/python docs/screenshots/take.py
    .venv/bin/python docs/screenshots/take.py --only start,queue --out /tmp/shots

Starts `avstudio serve` on a temporary data directory (`tests.e2e.studio`, the browser tests'
harness), seeds it with two operators' demos, a barely trained policy, its inference faults and
a clearance demo (`seed.py`), then drives Debian's headless Chromium at 1280 × 800 through the
pages as an operator does and writes one PNG a view into this folder. The viser views are
driven with keys planned on a local twin of the scene (`tests.e2e.driving`). A view whose page
this build does not have yet is skipped with a line saying so. Each PNG is kept under 300 kB
(`small_png.py` re-encodes a larger one with fewer colours).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path[:0] = [str(REPO), str(HERE)]
# The harness's waits only bound hangs: a busy machine gets more room, a fast one loses nothing.
os.environ.setdefault("AVSTUDIO_TEST_TIMEOUT_SCALE", "10")

from playwright.sync_api import Page, sync_playwright  # noqa: E402
from seed import seed_studio  # noqa: E402
from small_png import MAX_BYTES, shrink  # noqa: E402

from tests.e2e.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.e2e.driving import seeded_key_plan  # noqa: E402
from tests.e2e.pages import open_studio, session_of, wait_for_viser  # noqa: E402
from tests.e2e.studio import Studio, start_studio, stop_studio  # noqa: E402
from twin.env import BinPickingEnv  # noqa: E402

VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_MS = 120_000
OPERATOR = "ana"
OPERATORS_PAGE = "/operators.html"
MY_DEMOS_PAGES = ("/my-demos.html", "/mydemos.html", "/demos.html")


class Shots:
    """The browser, the studio and where the PNGs go; one method a view."""

    def __init__(self, studio: Studio, context, out: Path, log: Callable[[str], None]) -> None:
        self.studio, self.context, self.out, self.log = studio, context, out, log
        self.start: Page | None = None
        self.scratch: Page | None = None

    # -- helpers ---------------------------------------------------------------------------
    def save(self, page: Page, name: str) -> None:
        settle(page)
        path = self.out / f"{name}.png"
        page.screenshot(path=str(path), animations="disabled")
        if self.scratch is None:  # a blank page to re-encode PNGs in (small_png)
            self.scratch = self.context.new_page()
        size = shrink(path, self.scratch)
        self.log(
            f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {size // 1024} kB"
        )

    def page_exists(self, path: str) -> bool:
        return self.studio.client.get(path).status_code == 200

    def start_page(self) -> Page:
        if self.start is None:
            self.start = page = open_studio(self.context, self.studio)
            page.locator("#operator").fill(OPERATOR)
            page.get_by_role("button", name="Save").click()
        return self.start

    def press(self, page: Page, session_id: str, keys: list[str]) -> None:
        """Press keys in viser, each once the session applied the one before."""
        for key in keys:
            before = self.studio.session(session_id)["state"]["step"]
            page.keyboard.press(key)
            self.studio.wait_for(
                f"key {key}",
                lambda b=before: self.studio.session(session_id)["state"]["step"] > b,
            )

    # -- the views -------------------------------------------------------------------------
    def start_view(self) -> None:
        page = self.start_page()
        page.reload()
        page.locator("#status").filter(has_text="ok").wait_for()
        figure = page.locator("#stats-figure")
        if figure.count():
            figure.wait_for(state="visible")
        self.save(page, "start")

    def viser_views(self) -> None:
        """A VR demo by keys: mid-episode (recording), then at the grasp (success)."""
        start = self.start_page()
        start.goto(f"{self.studio.base_url}/")
        with self.context.expect_page() as opened:
            start.get_by_role("button", name="Open a VR session in viser").click()
        viser = opened.value
        sid = session_of(viser.url)
        wait_for_viser(viser)
        seed, keys = seeded_key_plan(BinPickingEnv, range(3, 30))
        self.studio.post(f"/api/sessions/{sid}/reset", {"seed": seed})
        viser.keyboard.press("R")
        self.studio.wait_for(
            "recording", lambda: self.studio.session(sid)["state"]["recording"] == "recording"
        )
        half = len(keys) * 2 // 3
        self.press(viser, sid, keys[:half])
        self.save(viser, "viser-episode")
        self.press(viser, sid, keys[half:])
        self.studio.wait_for("success", lambda: self.studio.session(sid)["state"]["success"])
        self.save(viser, "viser-success")
        viser.close()
        self.studio.call("DELETE", f"/api/sessions/{sid}")

    def queue_view(self) -> None:
        page = self.start_page()
        page.goto(f"{self.studio.base_url}/queue.html")
        page.locator("tr[data-fault] img.thumb").first.wait_for()
        self.save(page, "queue")

    def av_view(self) -> None:
        """The example fault's AV session: cloud, estimates, twin; the cloud at half opacity."""
        page = self.start_page()
        page.goto(f"{self.studio.base_url}/queue.html")
        row = page.locator('tr[data-fault="example-fault"]')
        with self.context.expect_page() as opened:
            row.get_by_role("button", name="Claim").click()
        viser = opened.value
        sid = session_of(viser.url)
        wait_for_viser(viser)
        if not set_slider(viser, "Cloud opacity", 0.5):
            self.log("av-view: no cloud opacity control in this build: the cloud as drawn")
        self.save(viser, "av-view")
        viser.close()
        self.studio.call("DELETE", f"/api/sessions/{sid}")

    def operators_view(self) -> None:
        if not self.page_exists(OPERATORS_PAGE):
            self.log(f"operators: skipped ({OPERATORS_PAGE} is not in this build)")
            return
        page = self.start_page()
        page.goto(f"{self.studio.base_url}{OPERATORS_PAGE}")
        page.locator("table tbody tr").first.wait_for()
        self.save(page, "operators")

    def my_demos_view(self) -> None:
        found = [p for p in MY_DEMOS_PAGES if self.page_exists(p)]
        if not found:
            self.log("my-demos: skipped (no my-demos page in this build)")
            return
        page = self.start_page()
        page.goto(f"{self.studio.base_url}{found[0]}")
        page.locator("table tbody tr").first.wait_for()
        self.save(page, "my-demos")


VIEWS = {
    "start": Shots.start_view,
    "viser": Shots.viser_views,
    "av": Shots.av_view,
    "queue": Shots.queue_view,
    "operators": Shots.operators_view,
    "my-demos": Shots.my_demos_view,
}


def settle(page: Page, frames: int = 30) -> None:
    """Let the page draw what it was sent: a few animation frames (viser renders on rAF)."""
    page.evaluate(
        """n => new Promise(done => { const tick = k => k ? requestAnimationFrame(() => tick(k - 1))
                                                          : done(); tick(n); })""",
        frames,
    )
    page.evaluate(  # viser's "software WebGL" notice says nothing about the studio: hide it
        """() => document.querySelectorAll('[role="alert"]').forEach(n => {
                 if (/Software WebGL/i.test(n.textContent)) n.style.visibility = "hidden"; })"""
    )


def set_slider(page: Page, label: str, value: float) -> bool:
    """Type ``value`` into the number box of viser's slider ``label``; False if there is none.

    viser draws a slider as a row: the label, the slider and a number box; the innermost block
    holding both the label and an input is that row.
    """
    name = page.get_by_text(label, exact=True)
    if not name.count():
        return False
    row = page.locator("div", has=name).filter(has=page.locator("input")).last
    box = row.locator("input:not([type=hidden])").last
    box.fill(str(value))
    box.press("Enter")
    return True


def log(line: str) -> None:
    print(line, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder for the PNGs")
    parser.add_argument("--only", default=",".join(VIEWS), help=f"views: {','.join(VIEWS)}")
    args = parser.parse_args(argv)
    wanted = [v.strip() for v in args.only.split(",") if v.strip()]
    unknown = sorted(set(wanted) - set(VIEWS))
    if unknown:
        print(f"error: unknown view(s) {unknown}; choose from {', '.join(VIEWS)}", file=sys.stderr)
        return 2
    if not CHROMIUM.exists():
        print(f"error: {CHROMIUM} is missing (make install puts it there)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="avstudio-shots-") as tmp:
        studio = start_studio(Path(tmp), token="screenshots")
        try:
            seed_studio(studio, log)
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
                context = browser.new_context(viewport=VIEWPORT)
                context.set_default_timeout(TIMEOUT_MS)
                shots = Shots(studio, context, args.out, log)
                for name in wanted:
                    VIEWS[name](shots)
                browser.close()
        finally:
            stop_studio(studio)
    big = [p.name for p in args.out.glob("*.png") if p.stat().st_size > MAX_BYTES]
    if big:
        print(f"error: over {MAX_BYTES // 1024} kB: {big}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

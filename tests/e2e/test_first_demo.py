"""docs/server.md's "First demo in 5 minutes", done step by step as a new operator would.

The doc's numbered list is the script: every numbered step has one function here under the
same bold title (`@step`), run in that order against a fresh `avstudio serve` started the way
`make run` starts it (no token given: the studio makes one and prints it in its link), in
headless Chromium. `test_the_doc_and_the_test_have_the_same_steps` (no browser, unit tier)
fails when a step is added, renamed or dropped on one side only.

The one thing done differently from a person: before driving, the VR scene is reset to a seed
(a person takes the random scene they got), so that the keys, planned on a local twin of the
same scene (`tests/e2e/driving.py`), are known to reach the grasp. Every key is pressed in
viser, one press a step, each after the session applied the one before.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import BrowserContext, Page, expect

from server.core.scenes import env_for_snapshot, load_snapshot
from tests.e2e.driving import seeded_key_plan, snapshot_key_plan
from tests.e2e.pages import session_of, wait_for_viser
from tests.e2e.studio import REPO, Studio, start_studio, stop_studio
from tests.polling import scaled
from twin.env import BinPickingEnv

DOC = REPO / "docs" / "server.md"
SECTION = "## First demo in 5 minutes"
OPERATOR = "ana"
STEP_LINE = re.compile(r"^(\d+)\. \*\*(.+?)\*\*")


def doc_steps(text: str | None = None) -> list[tuple[int, str]]:
    """The numbered steps (number, bold title) of the doc's "First demo in 5 minutes"."""
    text = DOC.read_text() if text is None else text
    assert SECTION in text, f"{DOC.name} has no section {SECTION!r}"
    body = text.split(SECTION, 1)[1].split("\n## ", 1)[0]
    return [(int(m[1]), m[2]) for line in body.splitlines() if (m := STEP_LINE.match(line))]


@dataclass
class Run:
    """What the steps share: the studio, the browser and what earlier steps found."""

    tmp: Path
    context: BrowserContext
    studio: Studio | None = None
    start: Page | None = None
    viser: Page | None = None
    found: dict[str, Any] = field(default_factory=dict)


STEPS: list[tuple[str, Callable[[Run], None]]] = []


def step(title: str) -> Callable[[Callable[[Run], None]], Callable[[Run], None]]:
    """Register a function as the doc step with this bold title (in definition order)."""

    def register(fn: Callable[[Run], None]) -> Callable[[Run], None]:
        STEPS.append((title, fn))
        return fn

    return register


def state_of(run: Run, session_id: str) -> dict[str, Any]:
    return run.studio.session(session_id)["state"]


def press_keys(run: Run, page: Page, session_id: str, keys: list[str]) -> dict[str, Any]:
    """Press each key in viser once the session applied the previous one (keys are one-shot)."""
    state = state_of(run, session_id)
    for key in keys:
        before = state["step"]
        page.keyboard.press(key)
        state = run.studio.wait_for(
            f"key {key} applied (step {before + 1})",
            lambda b=before: (s := state_of(run, session_id))["step"] > b and s,
        )
    return state


def panel(page: Page):
    """viser's GUI panel: where the AV Studio folder (mode, ids, state) is drawn."""
    return page.locator("body")


# -- the steps, in the doc's order ---------------------------------------------------------
@step("Start the studio.")
def start_the_studio(run: Run) -> None:
    run.studio = start_studio(run.tmp, token=None)  # as `make run`: a fresh dir, its own token
    assert "#token=" in run.studio.link, run.studio.log_tail()
    health = run.studio.get("/api/health")
    assert health["status"] == "ok"
    assert health["counts"]["faults_open"] >= 1  # the example fault is in the queue


@step("Open the link with the token.")
def open_the_link(run: Run) -> None:
    studio = run.studio
    run.start = page = run.context.new_page()
    page.on("dialog", lambda dialog: dialog.accept())  # a page that asks first: say yes
    page.goto(studio.link.replace("localhost", "127.0.0.1"))
    expect(page.locator("#status")).to_have_text("ok")
    expect(page.locator("#token-state")).to_contain_text("token is saved")
    page.locator("#operator").fill(OPERATOR)
    page.get_by_role("button", name="Save").click()
    assert page.evaluate("() => localStorage.getItem('avstudio.token')") == studio.token


@step("Open a VR session in viser.")
def open_vr_session(run: Run) -> None:
    with run.context.expect_page() as opened:
        run.start.get_by_role("button", name="Open a VR session in viser").click()
    run.viser = viser = opened.value
    sid = run.found["vr_session"] = session_of(viser.url)
    wait_for_viser(viser)
    session = run.studio.session(sid)
    assert (session["mode"], session["operator"]) == ("vr", OPERATOR)
    binding = re.compile(rf"VR\s+session\s+{sid}\s+scene\s+random\s+operator\s+{OPERATOR}")
    expect(panel(viser)).to_contain_text(binding)  # mode, the full id, scene, operator


@step("Drive to the grasp with the keys.")
def drive_to_the_grasp(run: Run) -> None:
    sid = run.found["vr_session"]
    seed, keys = seeded_key_plan(BinPickingEnv)
    run.found["vr_keys"] = keys
    run.studio.post(f"/api/sessions/{sid}/reset", {"seed": seed})  # a scene with a known route
    state = press_keys(run, run.viser, sid, keys)
    assert state["success"] and state["done"], state
    assert state["step"] == len(keys)
    expect(panel(run.viser)).to_contain_text(f"Success: grasp reached in {len(keys)} steps")


@step("Record, stop.")
def record_and_stop(run: Run) -> None:
    sid, keys = run.found["vr_session"], run.found["vr_keys"]
    run.viser.keyboard.press("R")
    run.studio.wait_for("recording", lambda: state_of(run, sid)["recording"] == "recording")
    assert state_of(run, sid)["step"] == 0  # back at the scene's start
    press_keys(run, run.viser, sid, keys)
    state = run.studio.wait_for(  # the grasp ends the episode: the recording stops by itself
        "review", lambda: (s := state_of(run, sid))["recording"] == "review" and s
    )
    demo = run.studio.get(f"/api/demos/{state['last_episode_id']}")
    assert (demo["status"], demo["success"], demo["n_steps"]) == ("pending", True, len(keys))
    run.found["vr_demo"] = demo["id"]


@step("Accept.")
def accept(run: Run) -> None:
    demo_id = run.found["vr_demo"]
    run.viser.get_by_role("button", name="Accept").click()
    run.studio.wait_for(
        "the demo accepted", lambda: run.studio.get(f"/api/demos/{demo_id}")["status"] == "accepted"
    )


@step("See it in my demos.")
def see_it_in_my_demos(run: Run) -> None:
    studio, demo_id, page = run.studio, run.found["vr_demo"], run.start
    page.get_by_role("link", name="My demos", exact=True).click()
    expect(page.locator("#operator-name")).to_have_text(OPERATOR)
    row = page.locator(f'tr[data-demo="{demo_id}"]')
    expect(row).to_have_attribute("data-status", "accepted")
    expect(row).to_contain_text("vr")
    mine = {d["id"]: d for d in studio.get(f"/api/demos?operator={OPERATOR}")}
    demo = mine[demo_id]
    assert (demo["status"], demo["mode"], demo["input_device"]) == ("accepted", "vr", "keyboard")
    count = studio.get("/api/health")["counts"]["demos"]
    page.get_by_role("link", name="Start", exact=True).click()
    expect(page.locator("#demos-count")).to_have_text(str(count))
    with studio.store() as store:
        assert store.info(demo_id).status == "accepted"


@step("Claim a fault from the queue.")
def claim_a_fault(run: Run) -> None:
    page = run.start
    page.get_by_role("link", name="Open the fault queue").click()
    fault = run.studio.get("/api/faults?status=open")[0]
    run.found["fault"] = fault
    row = page.locator(f'tr[data-fault="{fault["id"]}"]')
    with run.context.expect_page() as opened:
        row.get_by_role("button", name="Claim").click()
    run.viser = viser = opened.value
    sid = run.found["av_session"] = session_of(viser.url)
    wait_for_viser(viser)
    session = run.studio.session(sid)
    assert (session["mode"], session["fault_id"], session["operator"]) == (
        "av",
        fault["id"],
        OPERATOR,
    )
    binding = re.compile(rf"AV\s+session\s+{sid}\s+fault\s+{re.escape(fault['id'])}\b")
    expect(panel(viser)).to_contain_text(binding)  # the full fault id, never a random scene
    expect(row.locator(".badge")).to_have_text("claimed")


@step("Clear it in AV.")
def clear_it_in_av(run: Run) -> None:
    sid, fault = run.found["av_session"], run.found["fault"]
    with run.studio.store() as store:
        blob, _ = store.get_scene(fault["scene_id"])
    keys = snapshot_key_plan(env_for_snapshot, load_snapshot(blob))
    run.viser.keyboard.press("R")
    run.studio.wait_for("recording", lambda: state_of(run, sid)["recording"] == "recording")
    press_keys(run, run.viser, sid, keys)
    state = run.studio.wait_for(
        "review", lambda: (s := state_of(run, sid))["recording"] == "review" and s
    )
    demo = run.studio.get(f"/api/demos/{state['last_episode_id']}")
    assert (demo["status"], demo["mode"], demo["fault_id"]) == ("pending", "av", fault["id"])
    assert demo["success"], demo
    run.found["av_demo"] = demo["id"]


@step("Accept it.")
def accept_it(run: Run) -> None:
    studio, fault, demo_id = run.studio, run.found["fault"], run.found["av_demo"]
    run.viser.get_by_role("button", name="Accept").click()
    studio.wait_for(
        "the clearance demo accepted",
        lambda: studio.get(f"/api/demos/{demo_id}")["status"] == "accepted",
    )
    row = run.start.locator(f'tr[data-fault="{fault["id"]}"]')
    required, before = fault["required_demos"], fault["accepted_demos"]
    expect(row.locator("td.accepted")).to_have_text(f"{before + 1} / {required}")
    assert studio.get(f"/api/faults/{fault['id']}")["accepted_demos"] == before + 1
    # Done: close the session on the start page; the claim goes back to the queue.
    run.start.get_by_role("link", name="Start", exact=True).click()
    session_row = run.start.locator(f'tr[data-session="{run.found["av_session"]}"]')
    session_row.get_by_role("button", name="Close").click()
    studio.wait_for(
        "the fault back in the queue",
        lambda: studio.get(f"/api/faults/{fault['id']}")["status"] == "open",
    )


# -- the tests -----------------------------------------------------------------------------
def test_the_doc_and_the_test_have_the_same_steps():
    steps = doc_steps()
    assert [n for n, _ in steps] == list(range(1, len(steps) + 1)), f"numbering: {steps}"
    assert [title for _, title in steps] == [title for title, _ in STEPS], (
        "docs/server.md's 'First demo in 5 minutes' and tests/e2e/test_first_demo.py's @step "
        "titles differ: change both"
    )


def test_the_step_parser_reads_numbered_bold_titles():
    text = f"intro\n{SECTION}\n\n1. **One.** a\n   more\n2. **Two.** b\n\n## Next\n3. **No.**\n"
    assert doc_steps(text) == [(1, "One."), (2, "Two.")]


@pytest.fixture
def fresh_context(browser, tmp_path: Path) -> Iterator[tuple[BrowserContext, list[str]]]:
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.set_default_timeout(int(scaled(30) * 1000))
    errors: list[str] = []
    ctx.on(
        "weberror", lambda err: errors.append(f"{err.page.url if err.page else '?'}: {err.error}")
    )
    yield ctx, errors
    ctx.close()


@pytest.mark.e2e
def test_first_demo_in_five_minutes(fresh_context, tmp_path: Path):
    context, errors = fresh_context
    run = Run(tmp_path, context)
    try:
        for number, (title, fn) in enumerate(STEPS, 1):
            try:
                fn(run)
            except Exception as exc:
                log = run.studio.log_tail() if run.studio else ""
                raise AssertionError(f"step {number} ({title}) failed: {exc}\n{log}") from exc
        ours = [e for e in errors if run.studio and e.startswith(run.studio.base_url)]
        assert not ours, f"uncaught errors in the studio's pages: {ours}"
    finally:
        if run.studio is not None:
            stop_studio(run.studio)

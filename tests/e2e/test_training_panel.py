"""The start page's "Training & policies" and "Inference" panels: a refused start, policies and
activation; on a fresh studio, every shipped method offered, what each method's demos need
before submit, the whole error of a failed job, the inference trigger (a run, its progress,
Stop) and the success chart at 0 %."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from playwright.sync_api import Page, expect

from demos_store.synthetic import synthetic_episode
from server.core.jobs import NO_SERVICE
from tests.closed_loop_support import untrained_policy
from tests.e2e.conftest import TIMEOUT_MS
from tests.e2e.pages import open_studio
from tests.e2e.studio import Studio, start_studio, stop_studio
from tests.polling import scaled
from trainer.policies import PolicyRegistry

pytestmark = pytest.mark.e2e


def test_training_panel_shows_a_refused_job_and_activates_a_policy(studio, context, tmp_path):
    page = open_studio(context, studio, "/")
    panel = page.locator("#training-panel")
    expect(panel.locator("#policies tbody")).to_contain_text("No policies yet")

    # No trainer service runs next to this studio: the job is kept, failed, and the page says why.
    page.locator("#train-method").select_option("rl")
    page.locator("#train-steps").fill("4096")
    page.locator("#train-start").click()
    toast = page.locator(".toast.error")
    expect(toast).to_contain_text(
        "no trainer service is reachable on the bus", timeout=scaled(30) * 1000
    )
    row = panel.locator("#jobs tbody tr[data-job]").first
    expect(row).to_have_attribute("data-status", "failed")
    expect(row).to_contain_text("rl")

    # A policy appears in the studio's registry (as the hot reload would add it) and is activated.
    info = untrained_policy(PolicyRegistry(studio.data_dir / "policies"), tmp_path)
    policy_row = panel.locator(f'#policies tr[data-version="{info.version}"]')
    policy_row.get_by_role("button", name="Activate").click()
    expect(policy_row.locator(".badge")).to_have_text("active")
    assert studio.get("/api/health")["active_policy"] == info.version
    # The per-version success plot is shown exactly when the server answers it with an image.
    plot = httpx.get(f"{studio.base_url}/api/inference/stats.png")
    if plot.status_code == 200 and plot.headers["content-type"].startswith("image/"):
        expect(page.locator("#stats-figure")).to_be_visible()
        expect(page.locator("#stats-plot")).to_have_js_property("complete", True)
    else:
        expect(page.locator("#stats-figure")).to_be_hidden()


# -- a studio of its own: day one (no demos), then the policy's first runs ----------------------


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    s = start_studio(tmp_path_factory.mktemp("fresh-studio"))
    try:
        yield s
    finally:
        stop_studio(s)


@pytest.fixture
def fresh_page(browser, fresh: Studio) -> Iterator[Page]:
    """The fresh studio's start page in a new profile; uncaught page errors fail the test."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    ctx.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    ctx.on("weberror", lambda err: errors.append(str(err.error)))
    yield open_studio(ctx, fresh, "/")
    ctx.close()
    assert not errors, f"uncaught errors in the start page: {errors}\n{fresh.log_tail()}"


def test_day_one_the_start_page_says_what_each_method_needs_before_submit(fresh, fresh_page):
    page = fresh_page
    with fresh.store() as store:  # the day one: one accepted VR demo
        store.put(synthetic_episode(5, seed=0, mode="vr"), status="accepted")
    needs, start = page.locator("#train-needs"), page.locator("#train-start")
    # Every method the install ships is offered (GET /api/train/methods), REF still first.
    methods = fresh.get("/api/train/methods")
    expect(page.locator("#train-method option")).to_have_count(len(methods))
    expect(page.locator("#train-method")).to_have_value("ref")
    rlpd = page.locator('#train-method option[value="rlpd"]')
    expect(rlpd).to_have_attribute(
        "title", next(m for m in methods if m["name"] == "rlpd")["description"]
    )
    page.locator("#train-method").select_option("rlpd")
    expect(needs).to_contain_text("rlpd needs 100 accepted random-scene VR demos (you have 1")
    page.locator("#train-method").select_option("ref")
    expect(needs).to_have_text(
        "REF needs 100 accepted random-scene VR demos (you have 1: record 99 more); "
        "250 accepted AV fault-clearance demos (you have 0: record 250 more). "
        "Or train on what there is (1 demo)."
    )
    expect(start).to_be_disabled()  # before any submit: the default cannot work
    offer = page.locator("#train-available")
    expect(offer).to_be_visible()

    offer.click()  # the explicit choice: the method's parts, as many as the store has
    expect(page.locator("#train-selection")).to_have_value("available")
    expect(needs).to_have_text(
        "REF trains on what there is: 1 of 100 accepted random-scene VR demos and 0 of 250 "
        "accepted AV fault-clearance demos (1 demo in all)."
    )
    expect(start).to_be_enabled()
    expect(offer).to_be_hidden()

    page.locator("#train-selection").select_option("faults")
    expect(needs).to_contain_text("REF needs at least one demo")
    expect(start).to_be_disabled()
    page.locator("#train-method").select_option("rl")
    expect(needs).to_have_text("RL needs no demos: it learns from the twin's reward alone.")
    expect(start).to_be_enabled()

    # Submitted anyway (no trainer service here): the table shows the whole reason, not cut.
    page.locator("#train-steps").fill("2048")
    start.click()
    note = page.locator("#jobs tr.job-note td")
    expect(note).to_have_text(NO_SERVICE)
    assert len(NO_SERVICE) > 150  # what the table used to cut at 60 characters
    assert fresh.get("/api/train")[0]["selection"] == "faults"


def test_the_inference_trigger_runs_stops_and_charts_0_percent(fresh, fresh_page, tmp_path):
    page = fresh_page
    panel = page.locator("#inference-panel")
    info = untrained_policy(PolicyRegistry(fresh.data_dir / "policies"), tmp_path)
    fresh.post(f"/api/policies/{info.version}/activate")

    # Three episodes of an untrained policy: 0/3, the 422 (a bound 5.55e-17 over 0 %).
    page.locator("#infer-episodes").fill("3")
    page.locator("#infer-start").click()
    row = panel.locator("#runs tbody tr[data-run]").first
    expect(row.locator("td").nth(1)).to_have_text(info.version)
    expect(row).to_have_attribute("data-status", "done", timeout=scaled(240) * 1000)
    expect(row.locator("td").nth(3)).to_have_text(" 3 / 3")
    (stats,) = fresh.get("/api/inference/stats")
    assert (stats["episodes"], stats["successes"]) == (3, 0)
    expect(row.locator("td").nth(4)).to_have_text("0 % (0/3)")
    assert httpx.get(f"{fresh.base_url}/api/inference/stats.png").status_code == 200
    plot = page.locator("#stats-plot")
    expect(page.locator("#stats-figure")).to_be_visible()
    expect(plot).to_have_js_property("complete", True)
    assert page.evaluate("document.querySelector('#stats-plot').naturalWidth") > 0
    expect(page.locator("#stats-note")).to_be_hidden()

    # A continuous run goes until Stop; it ends after the episode under way.
    page.locator("#infer-continuous").check()
    expect(page.locator("#infer-episodes")).to_be_disabled()
    page.locator("#infer-start").click()
    endless = panel.locator("#runs tbody tr[data-run]").first
    expect(endless).to_have_attribute("data-status", "running")
    expect(endless.locator("td").nth(3)).to_contain_text("episode")
    endless.get_by_role("button", name="Stop").click()
    expect(endless).to_have_attribute("data-status", "stopped", timeout=scaled(120) * 1000)
    expect(endless.get_by_role("button", name="Stop")).to_have_count(0)

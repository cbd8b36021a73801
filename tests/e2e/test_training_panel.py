"""The start page's "Training & policies" panel: a refused start, policies and activation."""

from __future__ import annotations

import httpx
import pytest
from playwright.sync_api import expect

from tests.closed_loop_support import untrained_policy
from tests.e2e.pages import open_studio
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

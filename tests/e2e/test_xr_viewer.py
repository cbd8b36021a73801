"""The WebXR client without a headset: a 3D viewer of an AV scene with its point cloud."""

from __future__ import annotations

import numpy as np
import pytest
from playwright.sync_api import expect

from tests.e2e.pages import open_studio
from twin.env import BinPickingEnv

pytestmark = pytest.mark.e2e

N_POINTS = 2000


def av_snapshot_npz() -> bytes:
    """A twin snapshot with a captured cloud (points over the bin floor) and one pose estimate."""
    env = BinPickingEnv()
    try:
        env.reset(seed=5)
        snapshot = env.snapshot()
    finally:
        env.close()
    rng = np.random.default_rng(0)
    cloud = rng.uniform([-0.15, -0.11, 0.0], [0.15, 0.11, 0.06], size=(N_POINTS, 3))
    snapshot.arrays["cloud"] = cloud.astype(np.float32)
    snapshot.meta["estimates"] = [
        {"class": "shifting_rod", "confidence": 0.8, "position": [0, 0, 0.03], "wxyz": [1, 0, 0, 0]}
    ]
    return snapshot.to_bytes()


def test_viewer_without_xr_draws_the_av_cloud_and_follows_the_tcp(studio, context):
    res = studio.client.post(
        "/api/scenes", files={"file": ("scene.npz", av_snapshot_npz(), "application/octet-stream")}
    )
    assert res.status_code == 201, res.text
    fault = studio.post("/api/faults", {"scene_id": res.json()["scene_id"], "required_demos": 2})
    session = studio.post(
        "/api/sessions", {"mode": "av", "operator": "viewer-e2e", "fault_id": fault["id"]}
    )
    sid = session["id"]

    page = open_studio(context, studio, f"/xr.html?session={sid}")
    page.wait_for_function("window.avstudioXR && window.avstudioXR.ready")
    scene = page.evaluate("window.avstudioXR.scene")
    assert scene["cloudPoints"] == N_POINTS
    assert scene["estimates"] == 1 and scene["targets"] == 1
    expect(page.get_by_role("button", name="VR not available")).to_be_disabled()
    expect(page.locator("#hud")).to_contain_text(f"AV session {sid}")

    # An observer sees motion made elsewhere (here: the REST teleop route).
    studio.post(f"/api/sessions/{sid}/teleop", {"action": [0, 0, 1, 0, 0, 0]})
    step = studio.session(sid)["state"]["step"]
    expect(page.locator("#hud")).to_contain_text(f"step {step}")
    studio.call("DELETE", f"/api/sessions/{sid}", expect=204)
    studio.post(f"/api/faults/{fault['id']}/discard", {"reason": "e2e viewer scene"})

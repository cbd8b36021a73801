"""The closed loop end to end across OS processes, on real Zenoh over loopback.

`avstudio serve` and `avstudio trainer-service` run as subprocesses (fixture `closed_loop`,
tests/conftest.py); the test talks to the studio's REST API only and looks into the service's
own store. Each stage is a function taking the `Loop` state, so later stages (the inference
runner's faults in the queue, ...) append to `test_demos_train_hot_reload` as one more call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from tests.closed_loop_support import SMALL_JOB
from tests.polling import wait_for

DOWN, LEFT = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


@dataclass
class Loop:
    studio: object
    trainer: object
    demo_ids: list[str] = field(default_factory=list)
    job: dict | None = None
    policy: str | None = None
    timings: dict[str, float] = field(default_factory=dict)


def record_demos(loop: Loop) -> None:
    """Two VR demos recorded through the teleop API and accepted reach the service's store."""
    loop.demo_ids = [
        loop.studio.record_demo([DOWN] * 6 + [LEFT] * 4),
        loop.studio.record_demo([LEFT] * 5 + [DOWN] * 5),
    ]
    t0 = time.monotonic()
    wait_for(
        lambda: set(loop.demo_ids) <= loop.trainer.demo_ids(), timeout=60, what="demos streamed"
    )
    loop.timings["demo_streamed_s"] = time.monotonic() - t0


def train_and_hot_reload(loop: Loop) -> None:
    """POST /api/train (REF on those demos) → live progress → the policy is active here."""
    studio = loop.studio
    body = {
        "method": "ref",
        "steps": 2048,
        "seed": 0,
        "overrides": SMALL_JOB,
        "demos": [{"mode": "vr", "status": "accepted"}],
    }
    t0 = time.monotonic()
    job = studio.post("/api/train", 202, json=body).json()
    assert job["status"] in ("queued", "running") and job["method"] == "ref", job
    job_id = job["job_id"]

    def running():
        j = studio.get(f"/api/train/{job_id}")
        assert j["status"] != "failed", (j, loop.trainer.log_tail())
        return j if j["status"] in ("running", "done") and j["progress"]["step"] else None

    progress = wait_for(running, timeout=180, what="training progress")
    assert progress["progress"]["total"] == 2048
    loop.timings["submit_to_progress_s"] = time.monotonic() - t0

    def finished():
        j = studio.get(f"/api/train/{job_id}")
        assert j["status"] != "failed", (j, loop.trainer.log_tail())
        return j if j["status"] == "done" else None

    loop.job = wait_for(finished, timeout=300, what="the job to finish")
    loop.timings["submit_to_done_s"] = time.monotonic() - t0
    assert loop.job["progress"]["step"] == 2048 and loop.job["policy_version"]
    assert loop.job["progress"]["eta_s"] == 0.0
    loop.policy = loop.job["policy_version"]

    def active():
        return [p for p in studio.get("/api/policies") if p["active"]]

    (policy,) = wait_for(active, timeout=60, what="the policy hot-loaded")
    loop.timings["submit_to_active_s"] = time.monotonic() - t0
    assert policy["version"] == loop.policy and policy["method"] == "ref"
    assert studio.get("/api/health")["active_policy"] == loop.policy
    assert [j["job_id"] for j in studio.get("/api/train")] == [job_id]


def inference_faults(loop: Loop) -> None:
    """POST /api/inference with the hot-loaded policy → its failed grasps are in the queue."""
    studio = loop.studio
    body = {"episodes": 3, "seed": 2_000_000, "perception": False}
    t0 = time.monotonic()
    run = studio.post("/api/inference", 202, json=body).json()
    assert run["policy_version"] == loop.policy, run

    def finished():
        r = studio.get(f"/api/inference/{run['id']}")
        assert r["status"] != "failed", (r, studio.log_tail(20))
        return r if r["status"] == "done" else None

    run = wait_for(finished, timeout=180, what="the inference run")
    loop.timings["inference_3_episodes_s"] = time.monotonic() - t0
    assert run["done"] == 3 and run["faults"], run  # 2048 steps of training: it fails
    queued = {f["id"]: f for f in studio.get("/api/faults", params={"status": "open"})}
    assert set(run["faults"]) <= set(queued)
    assert {queued[f]["policy_version"] for f in run["faults"]} == {loop.policy}
    (stats,) = studio.get("/api/inference/stats")
    assert stats["policy_version"] == loop.policy and stats["episodes"] == 3


def test_demos_train_hot_reload(closed_loop):
    studio, trainer = closed_loop
    loop = Loop(studio, trainer)
    record_demos(loop)
    train_and_hot_reload(loop)
    inference_faults(loop)
    print("closed loop timings:", {k: round(v, 2) for k, v in loop.timings.items()})

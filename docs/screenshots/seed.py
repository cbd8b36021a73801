"""What the screenshot studio holds before its pictures are taken: demos, faults, a policy.

Everything goes through the studio's REST API, as an operator's browser or the trainer would
put it there, except the policy: a 512-step PPO run (`tests.server.tiny_policy`, a few seconds)
is added to the studio's own registry, which processes may share. Demos are driven with keys
planned on a local twin of each scene (`tests.e2e.driving`), so they reach the grasp.
"""

from __future__ import annotations

from typing import Any

from server.core.scenes import env_for_snapshot, load_snapshot
from tests.e2e.driving import seeded_key_plan, snapshot_key_plan
from tests.e2e.studio import Studio
from trainer.policies import PolicyRegistry
from twin.env import BinPickingEnv


def record_keys(studio: Studio, session_id: str, keys: list[str], accept: bool | None) -> str:
    """Record ``keys`` in a session; accept (True), discard (False) or leave pending (None)."""
    studio.post(f"/api/sessions/{session_id}/recording", {"action": "start"})
    studio.wait_for(
        "recording",
        lambda: studio.session(session_id)["state"]["recording"] == "recording",
    )
    for key in keys:
        studio.post(f"/api/sessions/{session_id}/teleop", {"key": key})
    state = studio.wait_for(
        "the recording stored",
        lambda: (s := studio.session(session_id)["state"])["recording"] == "review" and s,
    )
    if accept is not None:
        studio.post(
            f"/api/sessions/{session_id}/recording", {"action": "accept" if accept else "discard"}
        )
    return state["last_episode_id"]


def vr_demo(studio: Studio, operator: str, first_seed: int, accept: bool | None = True) -> str:
    """One keyboard VR demo by ``operator`` in the first seeded scene from ``first_seed`` on."""
    seed, keys = seeded_key_plan(BinPickingEnv, range(first_seed, first_seed + 20))
    session = studio.post(
        "/api/sessions",
        {"mode": "vr", "operator": operator, "input_device": "keyboard", "seed": seed},
    )
    try:
        return record_keys(studio, session["id"], keys, accept)
    finally:
        studio.call("DELETE", f"/api/sessions/{session['id']}")


def clearance_demo(studio: Studio, operator: str, fault: dict[str, Any]) -> str:
    """Claim ``fault`` as ``operator``, record a clearance demo to the grasp, accept it."""
    with studio.store() as store:
        blob, _ = store.get_scene(fault["scene_id"])
    keys = snapshot_key_plan(env_for_snapshot, load_snapshot(blob))
    session = studio.post(
        "/api/sessions",
        {"mode": "av", "operator": operator, "input_device": "keyboard", "fault_id": fault["id"]},
    )
    try:
        return record_keys(studio, session["id"], keys, True)
    finally:
        studio.call("DELETE", f"/api/sessions/{session['id']}")


def add_policy(studio: Studio) -> str:
    """A barely trained policy in the studio's registry, activated (it fails: faults follow)."""
    from tests.server.tiny_policy import tiny_run  # trains once, a few seconds

    info = PolicyRegistry(studio.data_dir / "policies").add_run(tiny_run())
    studio.post(f"/api/policies/{info.version}/activate")
    return info.version


def inference_faults(studio: Studio, episodes: int = 6) -> list[str]:
    """An inference run of the active policy; its failed grasps become faults (no perception)."""
    run = studio.post(
        "/api/inference",
        {"episodes": episodes, "seed": 0, "perception": False, "required_demos": 3},
    )
    done = studio.wait_for(
        "the inference run to finish",
        lambda: (
            (r := studio.get(f"/api/inference/{run['id']}"))["status"]
            in ("done", "failed", "stopped")
            and r
        ),
        timeout=300,
        every=0.5,
    )
    if done["status"] != "done":
        raise RuntimeError(f"inference run {run['id']} ended {done['status']}: {done['error']}")
    return list(done["faults"])


def seed_studio(studio: Studio, log=print) -> dict[str, Any]:
    """A few days' work in minutes: two operators' demos, a policy, its faults, a clearance."""
    demos = [
        vr_demo(studio, "ana", 0),
        vr_demo(studio, "ana", 20),
        vr_demo(studio, "bob", 40),
        vr_demo(studio, "ana", 60, accept=None),  # a pending one, for "my demos"
    ]
    log(f"seeded {len(demos)} VR demos")
    version = add_policy(studio)
    faults = inference_faults(studio)
    log(f"policy {version}: inference run made {len(faults)} fault(s)")
    cleared = []
    if faults:
        fault = studio.get(f"/api/faults/{faults[0]}")
        cleared.append(clearance_demo(studio, "bob", fault))
        log(f"bob cleared {fault['id']} once")
    return {"demos": demos, "policy": version, "faults": faults, "cleared": cleared}

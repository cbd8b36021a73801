"""Policy versions with known demo selections and inference success, beside a real store.

`add_versions` registers the tiny twin policy (tests.server.tiny_policy) under two versions
whose config.yaml select the effort history's demos (tests.demos_store.effort_store), and
records their inference episodes in the studio's real ``inference.sqlite``: v0001 2 of 10
successes on VR demos, v0002 5 of 10 on VR + AV fault demos (a 30-point gain).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import yaml

from server.core.inference_stats import InferenceStats
from tests.demos_store.effort_store import T0
from tests.server.tiny_policy import tiny_run
from trainer.policies import PolicyRegistry

VR = {"mode": "vr", "status": "accepted", "fault": False}
AV = {"mode": "av", "status": "accepted", "fault": True}
VERSIONS = (
    ("v0001-rl_il-effort01", T0 + 5, [VR], 2),
    ("v0002-ref-effort02", T0 + 25, [VR, AV], 5),
)


def _iso(ts: float) -> str:
    return datetime.fromtimestamp(ts, UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def register(data_dir: Path, version: str, created_at: str, demos: list[dict]) -> None:
    """The tiny policy under `version`, trained (its config says) on the selection `demos`."""
    run = tiny_run()
    config = yaml.safe_load((run / "config.yaml").read_text())
    PolicyRegistry(data_dir / "policies").add_files(
        (run / "policy.safetensors").read_bytes(),
        (run / "policy.json").read_text(),
        yaml.safe_dump({**config, "demos": demos, "behavioral_cloning": {"strength": 0.5}}),
        json.loads((run / "metrics.json").read_text()),
        {"created_at": created_at, "source": {"job": f"job-{version[:5]}"}},
        version,
    )


def add_versions(data_dir: Path) -> list[str]:
    stats = InferenceStats(data_dir / "inference.sqlite")
    try:
        for version, created, demos, wins in VERSIONS:
            register(data_dir, version, _iso(created), demos)
            for seed in range(10):
                result = {"success": seed < wins, "length": 50, "return": 0.0}
                stats.add("run-effort", version, seed, result)
    finally:
        stats.close()
    return [v[0] for v in VERSIONS]

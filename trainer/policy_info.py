"""What a policy version is called and what a list of versions shows (no torch, no files)."""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from typing import Any

from trainer.policy_errors import PolicyError

VERSION_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_SEQ_RE = re.compile(r"^v(\d+)-")


@dataclass(frozen=True)
class PolicyInfo:
    """One version as listed: what `meta.json` holds, plus whether it is active."""

    version: str
    method: str
    created_at: str
    sha256: str
    metrics: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    env_id: str | None = None
    active: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def seq_of(version: str) -> int:
    """The sequence number of a `v<seq>-...` version, else -1 (sorts first)."""
    match = _SEQ_RE.match(version)
    return int(match.group(1)) if match else -1


def sort_key(version: str) -> tuple[int, str]:
    return seq_of(version), version


def check_version(version: str) -> str:
    if not isinstance(version, str) or not VERSION_RE.match(version):
        raise PolicyError(
            f"invalid policy version {version!r}: use letters, digits, '.', '_' and '-' "
            "(at most 128 characters, not starting with a dot or dash)"
        )
    return version


def slug(method: str) -> str:
    slug = re.sub(r"[^a-z0-9_]+", "_", str(method).lower()).strip("_")
    return slug[:32] or "policy"


def _finite(value: Any) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def summarize_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The few numbers a list of policies shows: final success / reward / length, steps."""
    from trainer.evaluate import final_value

    summary: dict[str, Any] = {"num_timesteps": int(metrics.get("num_timesteps") or 0)}
    for key, name in (
        ("success_rate", "final_success"),
        ("reward_mean", "final_reward"),
        ("length_mean", "final_length"),
    ):
        try:
            summary[name] = _finite(final_value(metrics, key))
        except (KeyError, TypeError, ValueError):
            summary[name] = None
    for key in ("wall_time_s", "fps"):
        if key in metrics:
            summary[key] = _finite(metrics[key])
    deployed = metrics.get("deployed")
    if isinstance(deployed, dict):  # which checkpoint the version is, and why (validation)
        summary["deployed_step"] = deployed.get("timesteps")
        summary["validation_success"] = _finite(deployed.get("validation_success"))
        summary["validation_episodes"] = deployed.get("validation_episodes")
    return summary

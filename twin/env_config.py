"""Options of the bin-picking env, validated so that a wrong value fails at construction."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from twin.scene import SceneConfig


class EnvConfigError(ValueError):
    """An env option is unknown or out of range."""


@dataclass(frozen=True)
class EnvConfig:
    """Every knob of :class:`twin.env.BinPickingEnv` (see its docstring for their effect)."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    max_steps: int = 200
    control_dt: float = 0.04  # s of robot time per step (grasp duration = steps × control_dt)
    max_translation: float = 0.01  # m per step at action 1.0
    max_rotation: float = 0.1  # rad per step at action 1.0
    action_mode: str = "full"  # "full" or "single_axis"
    target_selection: str = "accessible"  # "accessible" or "any" graspable part
    success_reward: float = 1.0
    collision_penalty: float = 0.1
    dense_reward: bool = True
    dense_scale: float = 5.0
    dense_angle_weight: float = 0.3  # m of distance worth one radian of orientation error
    pose_noise_position: float = 0.002  # m, per axis
    pose_noise_angle: float = math.radians(2.0)  # rad
    pool_size: int = 64
    pool_seed: int = 0
    fill_cache_dir: str | None = "default"  # "default": $AVSTUDIO_CACHE or ~/.cache/avstudio

    def __post_init__(self) -> None:
        checks = [
            (self.max_steps >= 1, "max_steps must be >= 1"),
            (self.control_dt > 0, "control_dt must be > 0"),
            (0 < self.max_translation <= 0.05, "max_translation must be in (0, 0.05] m"),
            (0 < self.max_rotation <= 0.5, "max_rotation must be in (0, 0.5] rad"),
            (
                self.action_mode in ("full", "single_axis"),
                "action_mode must be 'full' or 'single_axis'",
            ),
            (
                self.target_selection in ("accessible", "any"),
                "target_selection must be 'accessible' or 'any'",
            ),
            (self.collision_penalty >= 0, "collision_penalty must be >= 0 (it is subtracted)"),
            (self.dense_scale >= 0 and self.dense_angle_weight >= 0, "dense weights must be >= 0"),
            (
                self.pose_noise_position >= 0 and self.pose_noise_angle >= 0,
                "pose noise must be >= 0",
            ),
            (self.pool_size >= 1, "pool_size must be >= 1"),
            (isinstance(self.scene, SceneConfig), "scene must be a twin.scene.SceneConfig"),
        ]
        for ok, message in checks:
            if not ok:
                raise EnvConfigError(f"{message} (got {self._value_for(message)})")

    def _value_for(self, message: str) -> Any:
        name = message.split()[0]
        return repr(getattr(self, name, None)) if hasattr(self, name) else "see above"

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with some options changed; unknown option names are refused."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise EnvConfigError(f"unknown env option(s) {unknown}; known: {sorted(names)}")
        if "scene" in changes and isinstance(changes["scene"], dict):
            changes["scene"] = SceneConfig(**changes["scene"])
        if "parts" in changes:
            raise EnvConfigError("set parts through scene=SceneConfig(parts=...)")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (part slots by name) for snapshots and logs."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "scene"}
        out["scene"] = {
            "parts": [p if isinstance(p, str) else p.name for p in self.scene.parts],
            "carrier": self.scene.carrier.name,
            "friction": self.scene.friction,
        }
        return out

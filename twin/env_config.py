"""Options of the bin-picking env, validated so that a wrong value fails at construction."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from twin.errors import TwinError
from twin.scene import SceneConfig


class EnvConfigError(TwinError, ValueError):
    """An env option is unknown or out of range."""


@dataclass(frozen=True)
class Range:
    """The allowed values of one numeric option: [lo, hi] (or (lo, hi] with ``open_lo``)."""

    lo: float
    hi: float
    integer: bool = False
    open_lo: bool = False

    def holds(self, value: Any) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        if self.integer and not isinstance(value, numbers.Integral):
            return False
        if not math.isfinite(value):
            return False
        return (self.lo < value if self.open_lo else self.lo <= value) and value <= self.hi

    def __str__(self) -> str:
        kind = "an integer" if self.integer else "a number"
        return f"{kind} in {'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}]"


# Every numeric option's range: an env built from any input (a stored or uploaded snapshot
# included) stays within these, so no option can make a session allocate or loop without bound.
OPTION_RANGES: dict[str, Range] = {
    "max_steps": Range(1, 100_000, integer=True),
    "control_dt": Range(0.001, 1.0),  # s
    "max_translation": Range(0, 0.05, open_lo=True),  # m per step
    "max_rotation": Range(0, 0.5, open_lo=True),  # rad per step
    "success_reward": Range(-1000, 1000),
    "collision_penalty": Range(0, 1000),
    "dense_scale": Range(0, 1000),
    "dense_angle_weight": Range(0, 100),
    "pose_noise_position": Range(0, 0.1),  # m
    "pose_noise_angle": Range(0, math.pi),  # rad
    "pool_size": Range(1, 4096, integer=True),
    "pool_seed": Range(0, 2**63 - 1, integer=True),
}
MAX_PART_SLOTS = 64  # part slots of one scene


def check_options(options: dict[str, Any]) -> None:
    """Refuse any numeric option of ``options`` outside :data:`OPTION_RANGES` (others pass)."""
    for name, allowed in OPTION_RANGES.items():
        if name in options and not allowed.holds(options[name]):
            raise EnvConfigError(f"{name} must be {allowed} (got {options[name]!r})")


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
        check_options({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        checks = [
            (
                self.action_mode in ("full", "single_axis"),
                "action_mode must be 'full' or 'single_axis'",
            ),
            (
                self.target_selection in ("accessible", "any"),
                "target_selection must be 'accessible' or 'any'",
            ),
            (isinstance(self.scene, SceneConfig), "scene must be a twin.scene.SceneConfig"),
        ]
        for ok, message in checks:
            if not ok:
                raise EnvConfigError(f"{message} (got {self._value_for(message)})")
        if isinstance(self.scene, SceneConfig) and not 1 <= len(self.scene.parts) <= MAX_PART_SLOTS:
            raise EnvConfigError(
                f"a scene holds 1..{MAX_PART_SLOTS} part slots (got {len(self.scene.parts)})"
            )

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

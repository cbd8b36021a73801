"""What an action does to the TCP pose: the env's action kinematics, pure and in one place.

:func:`apply_action` is the only implementation of "action → next TCP pose": the env steps
with it (v1 and v2) and the studio's policy preview draws its ghost with it, so the ghost is
exactly the pose the next ``step(action)`` reaches. The rules, for a ``(6,)`` action in the bin
frame:

- ``single_axis`` (the paper's mode): only the component of largest magnitude is kept;
- each component is clipped to [-1, 1] and scaled by ``max_translation`` (m) or
  ``max_rotation`` (rad); the translation's length is capped at ``max_translation``;
- the position is clamped to the bin's inner footprint and to ``Z_RANGE`` (fingertips 2 cm into
  the floor up to 35 cm above it);
- the rotation vector turns the TCP about the bin axes (applied on the left), unless the
  approach axis would then tilt more than ``MAX_TILT_DEG`` from straight down: then the
  orientation stays.

Pure Python floats on purpose: a step's kinematics are a few dozen float operations, far
cheaper than numpy's per-call overhead on 3-vectors (bench/twin_step.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from twin.rotations import quat_axes, quat_mul, rotvec_quat

Z_RANGE = (-0.02, 0.35)  # m, TCP height above the inner floor
MAX_TILT_DEG = 75.0  # the approach axis stays within this of straight down
ACTION_SIZE = 6

Vec = list[float]
Axes = tuple[list[float], list[float], list[float]]


class ActionError(ValueError):
    """An action that is not 6 finite numbers."""


@dataclass(frozen=True)
class ActionLimits:
    """Everything :func:`apply_action` needs of an env's configuration."""

    max_translation: float  # m per step at action 1.0
    max_rotation: float  # rad per step at action 1.0
    half_x: float  # m, half the bin's inner length
    half_y: float  # m, half the bin's inner width
    single_axis: bool = False
    z_min: float = Z_RANGE[0]
    z_max: float = Z_RANGE[1]
    min_cos_tilt: float = math.cos(math.radians(MAX_TILT_DEG))

    @classmethod
    def of(cls, config: Any) -> ActionLimits:
        """The limits of a :class:`twin.env_config.EnvConfig`."""
        hx, hy = config.scene.carrier.half_inner
        return cls(
            max_translation=config.max_translation,
            max_rotation=config.max_rotation,
            half_x=hx,
            half_y=hy,
            single_axis=config.action_mode == "single_axis",
        )


class TcpMove(NamedTuple):
    """One action's effect: the new pose, and the rotation when one was applied (a named
    tuple: built every step, and a frozen dataclass's __init__ costs a few times more)."""

    position: Vec  # m, bin frame
    wxyz: Vec  # orientation quaternion (MuJoCo's w, x, y, z)
    axes: Axes | None  # quat_axes(wxyz) when the orientation changed, else None (unchanged)
    rotvec: tuple[float, float, float] | None  # the applied rotation vector (rad), or None


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def check_action(action: Any) -> list[float]:
    """The action as 6 Python floats, or :class:`ActionError`."""
    if type(action) is np.ndarray and action.dtype in _FLOATS and action.shape == (ACTION_SIZE,):
        values = action.tolist()  # a policy's action: the same doubles, without a float64 copy
    else:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_SIZE,):
            raise ActionError(f"action must have shape (6,), got {a.shape}")
        values = a.tolist()
    total = sum(values)
    if total != total or total in (math.inf, -math.inf):  # NaN or inf, without numpy calls
        raise ActionError(f"action must be finite, got {values}")
    return values


def apply_action(
    limits: ActionLimits, position: Sequence[float], wxyz: Sequence[float], action: Any
) -> TcpMove:
    """The TCP pose after ``action`` from (``position``, ``wxyz``); nothing else is touched."""
    a = check_action(action)
    if limits.single_axis:
        k = max(range(ACTION_SIZE), key=lambda i: abs(a[i]))  # first of the largest, as argmax
        a = [v if i == k else 0.0 for i, v in enumerate(a)]
    mt, mr = limits.max_translation, limits.max_rotation
    dx, dy, dz = _unit_clip(a[0]) * mt, _unit_clip(a[1]) * mt, _unit_clip(a[2]) * mt
    n2 = dx * dx + dy * dy + dz * dz
    if n2 > mt * mt:
        scale = mt / math.sqrt(n2)
        dx, dy, dz = dx * scale, dy * scale, dz * scale
    hx, hy = limits.half_x, limits.half_y
    x, y, z = position[0] + dx, position[1] + dy, position[2] + dz
    p = [
        hx if x > hx else (-hx if x < -hx else x),
        hy if y > hy else (-hy if y < -hy else y),
        limits.z_max if z > limits.z_max else (limits.z_min if z < limits.z_min else z),
    ]
    q = [float(v) for v in wxyz]
    rx, ry, rz = a[3], a[4], a[5]
    if rx or ry or rz:
        rotvec = (_unit_clip(rx) * mr, _unit_clip(ry) * mr, _unit_clip(rz) * mr)
        turned = quat_mul(rotvec_quat(*rotvec), q)
        axes = quat_axes(turned)
        if -axes[2][2] >= limits.min_cos_tilt:
            return TcpMove(p, turned, axes, rotvec)
    return TcpMove(p, q, None, None)


def _unit_clip(v: float) -> float:
    return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)

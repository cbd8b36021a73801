"""Teleop input mapping: keys, TCP targets and WebXR controller poses become env actions.

Every function returns an action in the env's action space (``Box(-1, 1, (6,))``: translation
xyz then rotation vector xyz, each scaled to the env's per-step limits), so what is recorded is
exactly what the env applied.

- **Keys** (docs/api.md keymap, chosen to avoid viser's W/A/S/D/Q/E/arrow camera keys): one
  step on one axis per press, full scale by default; ``scale`` (the panel's speed slider, within
  :data:`KEY_SCALE_RANGE`) makes it finer for the last centimetres.
- **Targets** (the viser gizmo, REST ``target``, the XR clutch): :func:`servo_action` moves
  the TCP toward a pose within the per-step limits; :data:`REACHED_POSITION` and
  :data:`REACHED_ANGLE` say when the target counts as reached (then the loop stops stepping).
  :func:`check_target` refuses a target farther than :data:`MAX_COORDINATE_M` (or not finite,
  or not a rotation) before it reaches the loop.
- **WebXR**: :class:`XrClutch` maps the controller's grip pose (XR ``local-floor``, y up) to a
  world target relative to where the squeeze began: XR x → world x, XR y → world z,
  XR z → world −y.
"""

from __future__ import annotations

import math

import numpy as np

from server.core.errors import Invalid
from twin.rotations import mat_to_quat, mat_to_rotvec, quat_to_mat

KEYMAP: dict[str, tuple[int, float, str]] = {
    "I": (0, 1.0, "+x"),
    "K": (0, -1.0, "-x"),
    "J": (1, 1.0, "+y"),
    "L": (1, -1.0, "-y"),
    "U": (2, 1.0, "up (+z)"),
    "O": (2, -1.0, "down (-z)"),
    "Y": (3, 1.0, "roll + (about x)"),
    "H": (3, -1.0, "roll - (about x)"),
    "T": (4, 1.0, "pitch + (about y)"),
    "G": (4, -1.0, "pitch - (about y)"),
    "N": (5, 1.0, "yaw + (about z)"),
    "M": (5, -1.0, "yaw - (about z)"),
}
RECORD_KEY = "R"
KEY_SCALE_RANGE = (0.1, 1.0)  # a key step as a fraction of the env's per-step limits
REACHED_POSITION = 0.0005  # m: a target closer than this is reached
# m: the largest coordinate of a target or an XR pose. The bin is under 1 m across (the env
# keeps the TCP inside it); anything farther is a wrong unit or an attack, refused so that no
# huge number can overflow the servo into a NaN action.
MAX_COORDINATE_M = 10.0
REACHED_ANGLE = math.radians(0.5)
XR_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class TeleopError(Invalid, ValueError):
    """An input cannot be turned into an action (unknown key, bad pose)."""


def key_action(key: str, scale: float = 1.0) -> np.ndarray:
    """The action of one key press of the keymap (case-insensitive), ``scale`` of a full step
    (within `KEY_SCALE_RANGE`)."""
    lo, hi = KEY_SCALE_RANGE
    if not (isinstance(scale, int | float) and lo <= scale <= hi):
        raise TeleopError(f"a key step scale is a number in [{lo:g}, {hi:g}], got {scale!r}")
    entry = KEYMAP.get(key.upper())
    if entry is None:
        keys = " ".join(sorted(KEYMAP))
        raise TeleopError(f"key {key!r} is not in the keymap ({keys}; R toggles recording)")
    axis, sign, _ = entry
    action = np.zeros(6, dtype=np.float32)
    action[axis] = sign * float(scale)
    return action


def check_target(position, rotation) -> tuple[np.ndarray, np.ndarray]:
    """A TCP target as (position (3,), rotation (3, 3)) arrays; TeleopError when it is not one.

    The position must be finite and within ``MAX_COORDINATE_M`` of the bin frame's origin, the
    rotation a finite rotation matrix: what passes cannot make :func:`servo_action` non-finite.
    """
    try:
        p = np.asarray(position, dtype=float)
        r = np.asarray(rotation, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise TeleopError("a target is a position (3 numbers) and a rotation") from None
    if p.shape != (3,) or not np.isfinite(p).all():
        raise TeleopError("a target position must be 3 finite numbers (metres)")
    if np.abs(p).max() > MAX_COORDINATE_M:
        raise TeleopError(
            f"a target position must be within ±{MAX_COORDINATE_M:g} m of the bin "
            f"(the TCP workspace is the bin), got {p.tolist()}"
        )
    if r.shape != (3, 3) or not np.isfinite(r).all():
        raise TeleopError("a target rotation must be a finite 3x3 rotation matrix")
    if (
        np.abs(r).max() > 1.0 + 1e-6  # checked first: r @ r.T of a huge matrix overflows
        or np.abs(r @ r.T - np.eye(3)).max() > 1e-3
        or np.linalg.det(r) < 0
    ):
        raise TeleopError("a target rotation must be a rotation matrix (orthonormal, det +1)")
    return p, r


def servo_action(
    position: np.ndarray,
    rotation: np.ndarray,
    target_position: np.ndarray,
    target_rotation: np.ndarray,
    max_translation: float,
    max_rotation: float,
) -> np.ndarray | None:
    """One step's action from the TCP pose toward a target pose, or None when it is reached.

    Translation and rotation are each scaled down as a whole (direction kept) to the per-step
    limits; the rotation is the world-frame rotation vector the env premultiplies.
    """
    delta = np.asarray(target_position, float) - np.asarray(position, float)
    rotvec = mat_to_rotvec(np.asarray(target_rotation, float) @ np.asarray(rotation, float).T)
    dist, angle = float(np.linalg.norm(delta)), float(np.linalg.norm(rotvec))
    if dist < REACHED_POSITION and angle < REACHED_ANGLE:
        return None
    trans = delta / max_translation
    norm = float(np.linalg.norm(trans))
    if norm > 1.0:
        trans /= norm
    rot = rotvec / max_rotation
    peak = float(np.abs(rot).max())
    if peak > 1.0:
        rot /= peak
    if dist < REACHED_POSITION:
        trans[:] = 0.0
    if angle < REACHED_ANGLE:
        rot[:] = 0.0
    action = np.concatenate([trans, rot])
    if not np.isfinite(action).all():  # unreachable for a checked target; never a NaN step
        raise TeleopError("the target cannot be servoed to (non-finite action)")
    return np.clip(action, -1.0, 1.0).astype(np.float32)


def xyzw_to_matrix(xyzw) -> np.ndarray:
    x, y, z, w = (float(v) for v in xyzw)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        raise TeleopError("xyzw must be a finite, non-zero quaternion")
    return quat_to_mat(np.array([w, x, y, z]) / norm)


class XrClutch:
    """Relative motion while the squeeze button is held.

    ``update`` takes one XR pose message and returns the world target pose (position,
    rotation matrix) or None when the clutch is open. On the squeeze's rising edge it
    remembers the controller pose and the TCP pose; later poses move the target by the
    controller's motion since then, mapped to the world frame.
    """

    def __init__(self) -> None:
        self._anchor: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def engaged(self) -> bool:
        return self._anchor is not None

    def release(self) -> None:
        self._anchor = None

    def update(
        self, position, xyzw, squeeze: bool, tcp_position: np.ndarray, tcp_rotation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        if not squeeze:
            self._anchor = None
            return None
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise TeleopError("position must be 3 finite numbers")
        if np.abs(p).max() > MAX_COORDINATE_M:
            raise TeleopError(f"position must be within ±{MAX_COORDINATE_M:g} m (XR metres)")
        r = xyzw_to_matrix(xyzw)
        if self._anchor is None:
            self._anchor = (p, r, np.asarray(tcp_position, float), np.asarray(tcp_rotation, float))
        p0, r0, t0, tr0 = self._anchor
        target_p = t0 + XR_TO_WORLD @ (p - p0)
        delta_world = XR_TO_WORLD @ (r @ r0.T) @ XR_TO_WORLD.T
        return target_p, delta_world @ tr0


def pose_dict(position: np.ndarray, rotation: np.ndarray) -> dict[str, list[float]]:
    return {"position": np.asarray(position).tolist(), "wxyz": mat_to_quat(rotation).tolist()}
